//! `uavloc serve`: a static server for the web app — `index.html`, `www/` and `pkg/` from the
//! app folder, and a scene folder under `/scene/` — on loopback by default. GET and HEAD only;
//! paths never leave their folder.

use std::path::{Component, Path, PathBuf};
use std::sync::Arc;

/// The MIME type of a file by its extension.
pub fn mime(path: &Path) -> &'static str {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase()
        .as_str()
    {
        "html" => "text/html; charset=utf-8",
        "js" | "mjs" => "text/javascript; charset=utf-8",
        "wasm" => "application/wasm",
        "css" => "text/css; charset=utf-8",
        "json" => "application/json",
        "geojson" => "application/geo+json",
        "png" => "image/png",
        "jpg" | "jpeg" => "image/jpeg",
        "svg" => "image/svg+xml",
        "webp" => "image/webp",
        "txt" | "md" => "text/plain; charset=utf-8",
        "ply" => "application/octet-stream",
        "mp4" => "video/mp4",
        "webm" => "video/webm",
        _ => "application/octet-stream",
    }
}

/// Maps a request path to a file: `/` is `index.html`; `/scene/…` is under `scene`; `/www/…`
/// and `/pkg/…` are under `app`. Anything else, or any `..`, is `None`.
pub fn resolve(app: &Path, scene: Option<&Path>, url: &str) -> Option<PathBuf> {
    let path = url.split(['?', '#']).next().unwrap_or("");
    let path = percent_decode(path)?;
    let rel = path.strip_prefix('/')?;
    let rel = if rel.is_empty() { "index.html" } else { rel };
    let rel_path = Path::new(rel);
    if !rel_path
        .components()
        .all(|c| matches!(c, Component::Normal(_)))
    {
        return None;
    }
    let (first, rest) = rel.split_once('/').unwrap_or((rel, ""));
    match first {
        "index.html" if rest.is_empty() => Some(app.join("index.html")),
        "www" | "pkg" if !rest.is_empty() => Some(app.join(rel)),
        "scene" if !rest.is_empty() => scene.map(|s| s.join(rest)),
        _ => None,
    }
}

fn percent_decode(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = std::str::from_utf8(b.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

/// Serves until the process ends; `on_ready` gets the URL once the socket is bound.
pub fn serve(
    app: &Path,
    scene: Option<&Path>,
    host: &str,
    port: u16,
    on_ready: impl FnOnce(&str),
) -> Result<(), String> {
    if !app.join("index.html").is_file() {
        return Err(format!(
            "{}: no index.html here; run from the uavloc folder or pass --app",
            app.display()
        ));
    }
    if !app.join("pkg/uavloc.js").is_file() {
        return Err(format!(
            "{}: no pkg/uavloc.js; build the wasm package first (scripts/demo.sh does)",
            app.display()
        ));
    }
    let server = tiny_http::Server::http((host, port))
        .map_err(|e| format!("cannot listen on {host}:{port}: {e}"))?;
    let addr = server
        .server_addr()
        .to_ip()
        .map_or(format!("{host}:{port}"), |a| a.to_string());
    on_ready(&format!("http://{addr}/"));
    let server = Arc::new(server);
    let (app, scene) = (app.to_path_buf(), scene.map(Path::to_path_buf));
    let workers: Vec<_> = (0..4)
        .map(|_| {
            let (server, app, scene) = (server.clone(), app.clone(), scene.clone());
            std::thread::spawn(move || {
                for req in server.incoming_requests() {
                    answer(req, &app, scene.as_deref());
                }
            })
        })
        .collect();
    for w in workers {
        let _ = w.join();
    }
    Ok(())
}

fn header(k: &str, v: &str) -> tiny_http::Header {
    tiny_http::Header::from_bytes(k.as_bytes(), v.as_bytes()).expect("ASCII header")
}

fn answer(req: tiny_http::Request, app: &Path, scene: Option<&Path>) {
    use tiny_http::{Method, Response};
    let common = [
        header("X-Content-Type-Options", "nosniff"),
        header("Cache-Control", "no-cache"),
    ];
    let method_ok = matches!(req.method(), Method::Get | Method::Head);
    let file = resolve(app, scene, req.url()).filter(|p| p.is_file());
    let resp = match (method_ok, file) {
        (false, _) => Response::from_string("only GET and HEAD").with_status_code(405),
        (true, None) => Response::from_string("not found").with_status_code(404),
        (true, Some(p)) => match std::fs::read(&p) {
            Ok(bytes) => {
                let r = Response::from_data(bytes).with_header(header("Content-Type", mime(&p)));
                let _ = req.respond(common.into_iter().fold(r, |r, h| r.with_header(h)));
                return;
            }
            Err(e) => Response::from_string(e.to_string()).with_status_code(500),
        },
    };
    let _ = req.respond(common.into_iter().fold(resp, |r, h| r.with_header(h)));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_stay_inside_their_folders() {
        let (app, scene) = (Path::new("/app"), Some(Path::new("/s")));
        let r = |u| resolve(app, scene, u);
        assert_eq!(r("/"), Some(PathBuf::from("/app/index.html")));
        assert_eq!(r("/www/app.js?v=1"), Some(PathBuf::from("/app/www/app.js")));
        assert_eq!(
            r("/scene/xyz/19/1/2.jpg"),
            Some(PathBuf::from("/s/xyz/19/1/2.jpg"))
        );
        assert_eq!(r("/scene/a%20b.jpg"), Some(PathBuf::from("/s/a b.jpg")));
        for bad in [
            "/../etc/passwd",
            "/www/../Cargo.toml",
            "/src/lib.rs",
            "/scene/%2e%2e/x",
            "/scene/",
            "www/app.js",
        ] {
            assert_eq!(r(bad), None, "{bad}");
        }
        assert_eq!(resolve(app, None, "/scene/scene.json"), None);
        assert_eq!(mime(Path::new("a/b.WASM")), "application/wasm");
        assert_eq!(mime(Path::new("x.js")), "text/javascript; charset=utf-8");
    }
}
