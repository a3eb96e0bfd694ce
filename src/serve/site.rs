//! What `uavloc serve` may answer: which file a request path names (never one outside its
//! folder, through `..`, an absolute segment or a symlink), which `Host` headers it accepts
//! (DNS rebinding), and the headers each kind of file is sent with.

use std::path::{Path, PathBuf};

/// The folders served: the app (`index.html`, `www/`, `pkg/`), an optional scene folder under
/// `/scene/` and an optional models folder (the XFeat weights of `scripts/models.sh`) under
/// `/models/`, all canonical (symlinks resolved), and the host name the server was bound to.
#[derive(Clone, Debug)]
pub struct Site {
    pub app: PathBuf,
    pub scene: Option<PathBuf>,
    pub models: Option<PathBuf>,
    pub host: String,
}

/// Which folder a file came from: the app's files may run as the app; a scene's files and the
/// models are data and may not.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Origin {
    App,
    Data,
}

/// A file that may be served: a regular file, canonical, inside its folder.
#[derive(Debug, PartialEq, Eq)]
pub struct Served {
    pub path: PathBuf,
    pub origin: Origin,
    pub len: u64,
}

impl Site {
    /// Canonicalises the folders, so that a symlink's target can be checked against them.
    pub fn new(
        app: &Path,
        scene: Option<&Path>,
        models: Option<&Path>,
        host: &str,
    ) -> Result<Self, String> {
        let canon =
            |p: &Path| std::fs::canonicalize(p).map_err(|e| format!("{}: {e}", p.display()));
        Ok(Self {
            app: canon(app)?,
            scene: scene.map(canon).transpose()?,
            models: models.map(canon).transpose()?,
            host: host.to_string(),
        })
    }

    /// The file a request target names, if it may be served. Every segment is percent-decoded
    /// on its own and must be a plain name: an empty segment (`//`), `.`, `..`, or one holding
    /// `/`, `\` or NUL once decoded is refused. The file's canonical path (symlinks followed)
    /// must lie inside its folder and be a regular file (not a FIFO, device or folder).
    pub fn resolve(&self, target: &str) -> Option<Served> {
        let (root, origin, segments) = self.route(target)?;
        let mut path = root.to_path_buf();
        path.extend(&segments);
        let path = std::fs::canonicalize(&path).ok()?;
        let meta = std::fs::metadata(&path).ok()?;
        (path.starts_with(root) && meta.file_type().is_file()).then_some(Served {
            path,
            origin,
            len: meta.len(),
        })
    }

    /// The folder and the decoded segments below it, or `None` for anything not served.
    fn route(&self, target: &str) -> Option<(&Path, Origin, Vec<String>)> {
        let path = target.split(['?', '#']).next()?.strip_prefix('/')?;
        if path.is_empty() {
            return Some((&self.app, Origin::App, vec!["index.html".into()]));
        }
        let segments = path
            .split('/')
            .map(decode_segment)
            .collect::<Option<Vec<_>>>()?;
        let (first, rest) = segments.split_first()?;
        match first.as_str() {
            "index.html" if rest.is_empty() => Some((&self.app, Origin::App, segments)),
            "www" | "pkg" if !rest.is_empty() => Some((&self.app, Origin::App, segments)),
            "scene" if !rest.is_empty() => {
                Some((self.scene.as_deref()?, Origin::Data, rest.to_vec()))
            }
            "models" if !rest.is_empty() => {
                Some((self.models.as_deref()?, Origin::Data, rest.to_vec()))
            }
            _ => None,
        }
    }

    /// Whether a `Host` header is one this server answers to: an IP literal, `localhost`, or
    /// the name it was bound to, with any port. A DNS-rebinding page reaches a loopback server
    /// under its own domain name, which this refuses.
    pub fn host_allowed(&self, host: Option<&str>) -> bool {
        let Some(host) = host else { return false };
        let name = match host.strip_prefix('[') {
            Some(v6) => match v6.split_once(']') {
                Some((addr, port)) if port.is_empty() || port.starts_with(':') => addr,
                _ => return false,
            },
            None => host.rsplit_once(':').map_or(host, |(name, _)| name),
        };
        let name = name.to_ascii_lowercase();
        name == "localhost"
            || name.eq_ignore_ascii_case(&self.host)
            || name.parse::<std::net::IpAddr>().is_ok()
    }
}

/// One path segment, percent-decoded, if it is a plain file or folder name.
fn decode_segment(s: &str) -> Option<String> {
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
    let seg = String::from_utf8(out).ok()?;
    let plain = !matches!(seg.as_str(), "" | "." | "..") && !seg.contains(['/', '\\', '\0']);
    plain.then_some(seg)
}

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
        "mp4" => "video/mp4",
        "webm" => "video/webm",
        _ => "application/octet-stream",
    }
}

/// The app's Content-Security-Policy (the `<meta>` in index.html says the same, and a test keeps
/// them equal), plus what only a header can say: no framing. Other servers are reached over
/// https, or over plain http on this machine only (a tile, WMS or COG server on the laptop).
pub const APP_CSP: &str = "default-src 'self'; script-src 'self' 'wasm-unsafe-eval'; worker-src 'self'; style-src 'self'; img-src 'self' data: blob: https: http://localhost:* http://127.0.0.1:*; media-src 'self' blob:; connect-src 'self' https: http://localhost:* http://127.0.0.1:*; object-src 'none'; base-uri 'none'; form-action 'none'";

/// The headers a served file gets, beside its length. The app's files make the page cross-origin
/// isolated. A scene's files and the models are data: they run nothing on the app's origin (a
/// sandboxing CSP), and its HTML, SVG and XML are downloads.
pub fn headers(served: &Served) -> Vec<(&'static str, String)> {
    let mut h = vec![
        ("X-Content-Type-Options", "nosniff".to_string()),
        ("Cache-Control", "no-cache".into()),
        ("Referrer-Policy", "no-referrer".into()),
        ("X-Frame-Options", "DENY".into()),
        ("Cross-Origin-Resource-Policy", "same-origin".into()),
    ];
    let mime = mime(&served.path);
    match served.origin {
        Origin::App => {
            h.push(("Content-Type", mime.into()));
            // Cross-origin isolation, which the page's worker pool needs for shared memory
            // (www/pool.js); `credentialless` still lets the map load other sites' tiles.
            h.push(("Cross-Origin-Opener-Policy", "same-origin".into()));
            h.push(("Cross-Origin-Embedder-Policy", "credentialless".into()));
            h.push((
                "Content-Security-Policy",
                format!("{APP_CSP}; frame-ancestors 'none'"),
            ));
        }
        Origin::Data => {
            let active =
                mime.starts_with("text/html") || mime.contains("svg") || mime.contains("xml");
            let ext = served
                .path
                .extension()
                .and_then(|e| e.to_str())
                .unwrap_or("");
            let active =
                active || matches!(ext.to_ascii_lowercase().as_str(), "xml" | "xhtml" | "htm");
            if active {
                h.push(("Content-Type", "application/octet-stream".into()));
                h.push(("Content-Disposition", "attachment".into()));
            } else {
                h.push(("Content-Type", mime.into()));
            }
            h.push((
                "Content-Security-Policy",
                "default-src 'none'; sandbox; frame-ancestors 'none'".into(),
            ));
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An app folder and a scene folder with a file, a link inside and links out.
    fn site() -> (tempfile::TempDir, Site) {
        let dir = tempfile::tempdir().unwrap();
        let (app, scene, models, outside) = (
            dir.path().join("app"),
            dir.path().join("s"),
            dir.path().join("models"),
            dir.path().join("secret.txt"),
        );
        for d in [
            app.join("www"),
            app.join("pkg"),
            scene.join("xyz/19/1"),
            models.join("xfeat"),
        ] {
            std::fs::create_dir_all(d).unwrap();
        }
        for f in [
            app.join("index.html"),
            app.join("www/app.js"),
            app.join("Cargo.toml"),
            scene.join("xyz/19/1/2.jpg"),
            scene.join("a b.jpg"),
            models.join("xfeat/xfeat.pt"),
            outside.clone(),
        ] {
            std::fs::write(f, "x").unwrap();
        }
        std::os::unix::fs::symlink(&outside, scene.join("linked.txt")).unwrap();
        std::os::unix::fs::symlink(dir.path(), scene.join("up")).unwrap();
        std::os::unix::fs::symlink(scene.join("a b.jpg"), scene.join("inside.jpg")).unwrap();
        let site = Site::new(&app, Some(&scene), Some(&models), "127.0.0.1").unwrap();
        (dir, site)
    }

    #[test]
    fn paths_stay_inside_their_folders() {
        let (_dir, site) = site();
        let ok = |u: &str| {
            site.resolve(u).map(|s| {
                s.path
                    .strip_prefix(site.app.parent().unwrap())
                    .unwrap()
                    .to_path_buf()
            })
        };
        assert_eq!(ok("/"), Some(PathBuf::from("app/index.html")));
        assert_eq!(ok("/www/app.js?v=1"), Some(PathBuf::from("app/www/app.js")));
        assert_eq!(
            ok("/scene/xyz/19/1/2.jpg"),
            Some(PathBuf::from("s/xyz/19/1/2.jpg"))
        );
        assert_eq!(ok("/scene/a%20b.jpg"), Some(PathBuf::from("s/a b.jpg")));
        assert_eq!(
            ok("/models/xfeat/xfeat.pt"),
            Some(PathBuf::from("models/xfeat/xfeat.pt"))
        );
        assert_eq!(
            site.resolve("/models/xfeat/xfeat.pt").map(|s| s.origin),
            Some(Origin::Data),
            "weights are data, never the app"
        );
        assert_eq!(
            ok("/scene/inside.jpg"),
            Some(PathBuf::from("s/a b.jpg")),
            "a link inside is fine"
        );
        for bad in [
            "/../etc/passwd",
            "/www/../Cargo.toml",
            "/Cargo.toml",
            "/src/lib.rs",
            "/scene/%2e%2e/secret.txt",
            "/scene/..%2fsecret.txt",
            "/scene//etc/passwd",
            "/scene/%2fetc/passwd",
            "/scene/%2Fetc%2Fpasswd",
            "/scene/xyz//19/1/2.jpg",
            "/scene/./a%20b.jpg",
            "/scene/..\\secret.txt",
            "/scene/a%00b.jpg",
            "/scene/linked.txt",
            "/scene/up/secret.txt",
            "/scene/xyz",
            "/scene/",
            "/www/",
            "www/app.js",
            "//etc/passwd",
            "/scene/%zz",
            "/models/",
            "/models/xfeat",
            "/models/../secret.txt",
            "/models/xfeat/%2e%2e/%2e%2e/secret.txt",
        ] {
            assert_eq!(site.resolve(bad), None, "{bad}");
        }
        let no_scene = Site::new(&site.app, None, None, "127.0.0.1").unwrap();
        assert_eq!(no_scene.resolve("/scene/a%20b.jpg"), None);
        assert_eq!(no_scene.resolve("/models/xfeat/xfeat.pt"), None);
    }

    #[test]
    fn fifos_are_not_served() {
        let (_dir, site) = site();
        let fifo = site.scene.as_ref().unwrap().join("pipe");
        let ok = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success();
        assert!(ok, "mkfifo");
        assert_eq!(site.resolve("/scene/pipe"), None);
    }

    #[test]
    fn only_local_host_names_are_answered() {
        let (_dir, site) = site();
        for good in [
            "127.0.0.1:8080",
            "localhost:8080",
            "LOCALHOST",
            "[::1]:8080",
            "[::1]",
            "127.0.0.1",
        ] {
            assert!(site.host_allowed(Some(good)), "{good}");
        }
        for bad in [
            "evil.example:8080",
            "evil.example",
            "127.0.0.1.evil.example:80",
            "[::1]x",
            "",
            "localhost.:80",
        ] {
            assert!(!site.host_allowed(Some(bad)), "{bad}");
        }
        assert!(!site.host_allowed(None));
        let named = Site {
            host: "field-laptop".into(),
            ..site
        };
        assert!(named.host_allowed(Some("field-laptop:8080")));
    }

    #[test]
    fn scene_files_run_nothing() {
        let s = |p: &str, origin| Served {
            path: p.into(),
            origin,
            len: 1,
        };
        let get =
            |h: &[(&str, String)], k: &str| h.iter().find(|(n, _)| *n == k).map(|(_, v)| v.clone());
        let page = headers(&s("evil.html", Origin::Data));
        assert_eq!(
            get(&page, "Content-Disposition").as_deref(),
            Some("attachment")
        );
        assert_eq!(
            get(&page, "Content-Type").as_deref(),
            Some("application/octet-stream")
        );
        assert!(
            get(&page, "Content-Security-Policy")
                .unwrap()
                .contains("sandbox")
        );
        let svg = headers(&s("x.SVG", Origin::Data));
        assert_eq!(
            get(&svg, "Content-Disposition").as_deref(),
            Some("attachment")
        );
        let jpg = headers(&s("f/001.jpg", Origin::Data));
        assert_eq!(get(&jpg, "Content-Type").as_deref(), Some("image/jpeg"));
        let app = headers(&s("index.html", Origin::App));
        assert!(
            get(&app, "Content-Security-Policy")
                .unwrap()
                .ends_with("frame-ancestors 'none'")
        );
        assert_eq!(
            get(&app, "Cross-Origin-Embedder-Policy").as_deref(),
            Some("credentialless")
        );
        assert_eq!(
            get(&app, "Cross-Origin-Opener-Policy").as_deref(),
            Some("same-origin")
        );
        assert_eq!(mime(Path::new("a/b.WASM")), "application/wasm");
    }

    #[test]
    fn the_header_csp_is_the_pages() {
        let html = include_str!("../../index.html");
        assert!(
            html.contains(&format!("content=\"{APP_CSP}\"")),
            "index.html's CSP <meta> differs from serve::site::APP_CSP"
        );
    }
}
