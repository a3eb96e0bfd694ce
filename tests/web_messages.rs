//! Browser tests: the page ↔ worker messages (src/web/messages.rs) are checked by the side that
//! receives them, pass JS objects through untouched, and name a bad field.
#![cfg(target_arch = "wasm32")]

use js_sys::{Array, Map, Object, Reflect, SharedArrayBuffer, Uint8Array};
use uavloc::web::messages::{page_message, pool_message, worker_message};
use wasm_bindgen::{JsCast, JsValue};
use wasm_bindgen_test::*;

wasm_bindgen_test_configure!(run_in_browser);

fn obj(fields: &[(&str, JsValue)]) -> JsValue {
    let o = Object::new();
    for (k, v) in fields {
        Reflect::set(&o, &(*k).into(), v).unwrap();
    }
    o.into()
}

fn get(o: &JsValue, k: &str) -> JsValue {
    Reflect::get(o, &k.into()).unwrap()
}

fn error(r: Result<JsValue, wasm_bindgen::JsError>) -> String {
    let e: JsValue = r.expect_err("an error").into();
    e.dyn_into::<js_sys::Error>().unwrap().message().into()
}

fn run_message(options: JsValue) -> (JsValue, Map) {
    let files = Map::new();
    files.set(&"frames/0.jpg".into(), &Uint8Array::new_with_length(3));
    let m = obj(&[
        ("kind", "run".into()),
        ("sceneJson", "{}".into()),
        ("files", files.clone().into()),
        ("base", JsValue::NULL),
        ("options", options),
        ("weights", JsValue::NULL),
        ("usePool", true.into()),
    ]);
    (m, files)
}

#[wasm_bindgen_test]
fn a_run_message_keeps_its_files_and_options() {
    let options = obj(&[("top_k", 5.into()), ("matcher", "learned".into())]);
    let (m, files) = run_message(options);
    let got = worker_message(m).unwrap();
    assert_eq!(get(&got, "kind"), "run");
    assert!(
        Object::is(&get(&got, "files"), &files),
        "the same Map, not a copy"
    );
    assert!(get(&got, "base").is_null(), "no base stays null");
    assert_eq!(get(&got, "usePool"), true);
    let o = get(&got, "options");
    assert_eq!(get(&o, "top_k"), 5);
    assert_eq!(get(&o, "matcher"), "learned");
    assert!(get(&o, "engine").is_null());
}

#[wasm_bindgen_test]
fn a_bad_run_message_names_its_field() {
    let (m, _) = run_message(obj(&[("top_k", "five".into())]));
    let e = error(worker_message(m));
    assert!(e.contains("`run`") && e.contains("five"), "{e}");
    let (m, _) = run_message(obj(&[("topk", 5.into())]));
    let e = error(worker_message(m));
    assert!(e.contains("topk"), "{e}");
    let (m, _) = run_message(obj(&[]));
    Reflect::delete_property(m.unchecked_ref::<Object>(), &"sceneJson".into()).unwrap();
    let e = error(worker_message(m));
    assert!(e.contains("sceneJson"), "{e}");
    let m = obj(&[("kind", "done".into())]);
    let e = error(worker_message(m));
    assert!(e.contains("no such message") && e.contains("run"), "{e}");
    let e = error(worker_message("run".into()));
    assert!(e.contains("string `kind`"), "{e}");
}

#[wasm_bindgen_test]
fn weights_and_pool_messages_are_checked() {
    let xfeat = obj(&[("kind", "weights".into()), ("model", "xfeat".into())]);
    assert_eq!(get(&worker_message(xfeat).unwrap(), "model"), "xfeat");
    let url = obj(&[("url", "https://example.org/model.pt".into())]);
    let vggt = obj(&[("kind", "weights".into()), ("source", url.clone())]);
    let got = worker_message(vggt).unwrap();
    assert_eq!(get(&got, "model"), "vggt");
    assert!(Object::is(&get(&got, "source"), &url));
    let bad = obj(&[("kind", "weights".into()), ("source", obj(&[]))]);
    assert!(error(worker_message(bad)).contains("{url} or {file}"));
    let bad = obj(&[("kind", "weights".into()), ("model", "dino".into())]);
    assert!(error(worker_message(bad)).contains("dino"));

    let handles = |data: Array, ports: Array| {
        let h = obj(&[
            ("ctrl", SharedArrayBuffer::new(36).into()),
            ("data", data.into()),
            ("ports", ports.into()),
        ]);
        obj(&[("kind", "pool".into()), ("handles", h)])
    };
    let one = |v: JsValue| Array::of1(&v);
    let good = handles(
        one(SharedArrayBuffer::new(8).into()),
        one(Object::new().into()),
    );
    assert!(worker_message(good).is_ok());
    let e = error(worker_message(handles(Array::new(), one(JsValue::NULL))));
    assert!(e.contains("0 data buffers and 1 ports"), "{e}");
    let e = error(worker_message(handles(one(1.into()), one(JsValue::NULL))));
    assert!(e.contains("handles.data[0]"), "{e}");
    let e = error(worker_message(obj(&[
        ("kind", "forget".into()),
        ("x", 1.into()),
    ])));
    assert!(e.contains("`forget`") && e.contains('x'), "{e}");
}

#[wasm_bindgen_test]
fn the_page_reads_the_workers_messages() {
    let page = Object::new();
    let done = obj(&[
        ("kind", "done".into()),
        ("page", page.clone().into()),
        ("ms", 1234.5.into()),
        ("poolMemory", JsValue::NULL),
    ]);
    let got = page_message(done).unwrap();
    assert!(Object::is(&get(&got, "page"), &page));
    assert_eq!(get(&got, "ms"), 1234.5);
    let progress = obj(&[
        ("kind", "progress".into()),
        ("stage", "gallery".into()),
        ("share", 0.25.into()),
    ]);
    assert_eq!(get(&page_message(progress).unwrap(), "stage"), "gallery");
    for kind in ["warning", "info", "error"] {
        let m = obj(&[("kind", kind.into()), ("text", "a line".into())]);
        assert_eq!(get(&page_message(m).unwrap(), "text"), "a line");
    }
    let m = obj(&[("kind", "weights-error".into()), ("text", "404".into())]);
    assert_eq!(get(&page_message(m).unwrap(), "inRun"), false);
    let m = obj(&[("kind", "progress".into()), ("stage", "gallery".into())]);
    assert!(error(page_message(m)).contains("share"));
    let m = obj(&[("kind", "run".into())]);
    assert!(error(page_message(m)).contains("no such message"));
}

#[wasm_bindgen_test]
fn a_pool_worker_reads_its_jobs() {
    let bytes = Uint8Array::new_with_length(16);
    let job = obj(&[
        ("kind", "job".into()),
        ("stage", "alignment".into()),
        ("bytes", bytes.clone().into()),
    ]);
    let got = pool_message(job).unwrap();
    assert!(
        Object::is(&get(&got, "bytes"), &bytes),
        "the bytes are not copied"
    );
    let bad = obj(&[
        ("kind", "context".into()),
        ("stage", "alignment".into()),
        ("bytes", Array::new().into()),
    ]);
    let e = error(pool_message(bad));
    assert!(e.contains("`context`") && e.contains("Uint8Array"), "{e}");
}

#[wasm_bindgen_test]
async fn run_scene_refuses_an_option_it_does_not_know() {
    let options = obj(&[("top_k", 5.into()), ("topk", 5.into())]);
    let noop = js_sys::Function::new_no_args("");
    let r = uavloc::web::run::run_scene("{}", Map::new(), Map::new(), options, noop).await;
    let e = r.unwrap_err().as_string().unwrap();
    assert!(e.contains("options: unknown field `topk`"), "{e}");
}
