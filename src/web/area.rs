//! The search area on the map: drawn with the mouse (after [`draw_area`], drag a rectangle; the
//! map does not pan meanwhile) or typed in the page's fields and shown with [`show_area`]; one
//! dashed rectangle either way.

use super::map::with_map;
use crate::geo::BBox;
use js_sys::{Function, Reflect};
use leaflet::{LatLng, LatLngBounds, Map, MouseEvent, PolylineOptions, Rectangle};
use std::cell::RefCell;
use wasm_bindgen::prelude::*;

#[derive(Default)]
struct Area {
    rect: Option<Rectangle>,
    /// Set while drawing: called with the drawn `{west, south, east, north}`.
    on_done: Option<Function>,
    /// The corner where the drag started.
    start: Option<LatLng>,
    hooked: bool,
}

thread_local! {
    static AREA: RefCell<Area> = RefCell::new(Area::default());
}

/// Lets the next mouse drag on the map draw the search area; `on_done` gets its bounds.
#[wasm_bindgen(js_name = drawArea)]
pub fn draw_area(on_done: Function) -> Result<(), JsValue> {
    with_map(|map| {
        AREA.with(|a| {
            let mut a = a.borrow_mut();
            if !a.hooked {
                map.on_mouse_down(Box::new(|e: MouseEvent| AREA.with(|a| press(a, &e))));
                map.on_mouse_move(Box::new(|e: MouseEvent| AREA.with(|a| drag(a, &e))));
                let m = map.clone();
                map.on_mouse_up(Box::new(move |e: MouseEvent| {
                    AREA.with(|a| release(a, &m, &e))
                }));
                a.hooked = true;
            }
            a.on_done = Some(on_done);
            a.start = None;
        });
        set_drawing(map, true)
    })?
}

/// Shows `{west, south, east, north}` as the search area (null removes it).
#[wasm_bindgen(js_name = showArea)]
pub fn show_area(bbox: JsValue) -> Result<(), JsValue> {
    let b: Option<BBox> = serde_wasm_bindgen::from_value(bbox)
        .map_err(|e| JsValue::from_str(&format!("search area: {e}")))?;
    with_map(|map| AREA.with(|a| outline(&mut a.borrow_mut(), map, b.as_ref())))
}

fn press(a: &RefCell<Area>, e: &MouseEvent) {
    let mut a = a.borrow_mut();
    if a.on_done.is_some() {
        a.start = Some(e.lat_lng());
    }
}

fn drag(a: &RefCell<Area>, e: &MouseEvent) {
    let mut a = a.borrow_mut();
    if let (Some(s), Some(r)) = (a.start.clone(), a.rect.as_ref()) {
        r.set_bounds(&LatLngBounds::new(&s, &e.lat_lng()));
    } else if let Some(s) = a.start.clone() {
        a.rect = Some(rectangle(&LatLngBounds::new(&s, &e.lat_lng())));
        with_map(|m| a.rect.as_ref().map(|r| r.add_to(m))).ok();
    }
}

fn release(a: &RefCell<Area>, map: &Map, e: &MouseEvent) {
    let (start, done) = {
        let mut a = a.borrow_mut();
        match a.start.take() {
            Some(s) => (s, a.on_done.take()),
            None => return,
        }
    };
    let end = e.lat_lng();
    let b = BBox {
        west: start.lng().min(end.lng()),
        south: start.lat().min(end.lat()),
        east: start.lng().max(end.lng()),
        north: start.lat().max(end.lat()),
    };
    outline(&mut a.borrow_mut(), map, Some(&b));
    let _ = set_drawing(map, false);
    if let (Some(f), Ok(v)) = (done, serde_wasm_bindgen::to_value(&b)) {
        let _ = f.call1(&JsValue::NULL, &v);
    }
}

/// Replaces the area's rectangle with `b`'s (or none).
fn outline(a: &mut Area, map: &Map, b: Option<&BBox>) {
    if let Some(r) = a.rect.take() {
        r.remove();
    }
    if let Some(b) = b {
        let r = rectangle(&LatLngBounds::new(
            &LatLng::new(b.south, b.west),
            &LatLng::new(b.north, b.east),
        ));
        r.add_to(map);
        a.rect = Some(r);
    }
}

fn rectangle(bounds: &LatLngBounds) -> Rectangle {
    let o = PolylineOptions::new();
    o.set_color("#ffd23f".into());
    o.set_weight(2.0);
    o.set_dash_array("6 4".into());
    o.set_fill_opacity(0.08);
    o.set_interactive(false);
    o.set_class_name(AREA_CLASS.into());
    Rectangle::new_with_options(bounds, &o)
}

/// Map panning off (and a crosshair) while drawing, back on after.
fn set_drawing(map: &Map, on: bool) -> Result<(), JsValue> {
    let dragging = Reflect::get(map, &"dragging".into())?;
    let method = if on { "disable" } else { "enable" };
    let f: Function = Reflect::get(&dragging, &method.into())?.dyn_into()?;
    f.call0(&dragging)?;
    let c = map.get_container();
    let others: Vec<String> = c
        .class_name()
        .split_whitespace()
        .filter(|k| *k != DRAWING_CLASS)
        .map(str::to_owned)
        .collect();
    let extra = if on {
        Some(DRAWING_CLASS.to_owned())
    } else {
        None
    };
    c.set_class_name(
        &others
            .into_iter()
            .chain(extra)
            .collect::<Vec<_>>()
            .join(" "),
    );
    Ok(())
}

/// The area rectangle's class.
const AREA_CLASS: &str = "uavloc-area";

/// The map container's class while drawing (a crosshair cursor in style.css).
const DRAWING_CLASS: &str = "uavloc-drawing";
