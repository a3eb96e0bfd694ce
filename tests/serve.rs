//! `uavloc serve` over real sockets: traversal (encoded, doubled, absolute, symlinked), the
//! `Host` check, bodies huge or never sent, slow clients and many at once. Loopback only; the
//! timeouts are shortened so that each case is bounded to a few seconds.
#![cfg(not(target_arch = "wasm32"))]

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::time::{Duration, Instant};

use uavloc::serve::{Limits, serve};

const LIMITS: Limits = Limits {
    header_timeout: Duration::from_secs(1),
    io_timeout: Duration::from_secs(2),
    max_connections: 64,
    max_head_bytes: 16 * 1024,
};

/// A running server over a temporary app, scene and models folder; the scene has `big.bin`
/// (8 MiB), `f.jpg`, a symlink out (`linked.txt`), a folder link out (`up`), and `page.html`; the
/// models `xfeat/xfeat.pt`.
struct Server {
    _dir: tempfile::TempDir,
    addr: String,
}

fn start() -> Server {
    let dir = tempfile::tempdir().unwrap();
    let (app, scene, models) = (
        dir.path().join("app"),
        dir.path().join("scene"),
        dir.path().join("models"),
    );
    std::fs::create_dir_all(app.join("pkg")).unwrap();
    std::fs::create_dir_all(models.join("xfeat")).unwrap();
    std::fs::write(models.join("xfeat/xfeat.pt"), "weights").unwrap();
    std::fs::create_dir_all(&scene).unwrap();
    std::fs::write(app.join("index.html"), "<html>app</html>").unwrap();
    std::fs::write(app.join("pkg/uavloc.js"), "// js").unwrap();
    std::fs::write(dir.path().join("secret.txt"), "SECRET").unwrap();
    std::fs::write(scene.join("f.jpg"), "jpeg bytes").unwrap();
    std::fs::write(scene.join("page.html"), "<script>alert(1)</script>").unwrap();
    std::fs::write(scene.join("big.bin"), big()).unwrap();
    std::os::unix::fs::symlink(dir.path().join("secret.txt"), scene.join("linked.txt")).unwrap();
    std::os::unix::fs::symlink(dir.path(), scene.join("up")).unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let (a, s) = (app.clone(), scene.clone());
    std::thread::spawn(move || {
        let r = serve(&a, Some(&s), Some(&models), "127.0.0.1", 0, LIMITS, |url| {
            tx.send(url.to_string()).unwrap()
        });
        panic!("serve returned: {r:?}");
    });
    let url = rx
        .recv_timeout(Duration::from_secs(10))
        .expect("server URL");
    let addr = url
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .to_string();
    Server { _dir: dir, addr }
}

fn big() -> Vec<u8> {
    (0..8u32 << 20)
        .map(|i| (i.wrapping_mul(2654435761) >> 24) as u8)
        .collect()
}

/// Sends a raw request (no normalisation, like `curl --path-as-is`) and reads the whole answer.
fn raw(addr: &str, request: &str) -> (u16, String, Vec<u8>) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(request.as_bytes()).unwrap();
    let mut buf = Vec::new();
    let _ = s.read_to_end(&mut buf);
    let split = buf
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a response head")
        + 4;
    let head = String::from_utf8_lossy(&buf[..split]).to_string();
    let status = head.split(' ').nth(1).unwrap().parse().unwrap();
    (status, head, buf[split..].to_vec())
}

fn get(addr: &str, path: &str) -> (u16, String, Vec<u8>) {
    raw(
        addr,
        &format!("GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"),
    )
}

#[test]
fn traversal_never_leaves_the_folders() {
    let srv = start();
    assert_eq!(get(&srv.addr, "/scene/f.jpg").0, 200);
    for path in [
        "/scene//etc/passwd",
        "/scene/%2fetc/passwd",
        "/scene/%2Fetc%2Fshadow",
        "/scene/..%2fsecret.txt",
        "/scene/%2e%2e/secret.txt",
        "/scene/../secret.txt",
        "/www/../../secret.txt",
        "/scene/linked.txt",
        "/scene/up/secret.txt",
        "//etc/passwd",
        "/scene/.%2e/secret.txt",
        "/scene/x%00.jpg",
    ] {
        let (status, _, body) = get(&srv.addr, path);
        assert_eq!(status, 404, "{path}");
        assert!(!String::from_utf8_lossy(&body).contains("SECRET"), "{path}");
        assert!(!String::from_utf8_lossy(&body).contains("root:"), "{path}");
    }
}

#[test]
fn foreign_host_names_and_bodies_are_refused() {
    let srv = start();
    let req = |host: &str| {
        format!("GET /scene/f.jpg HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n")
    };
    assert_eq!(raw(&srv.addr, &req("rebind.attacker.example:8080")).0, 421);
    assert_eq!(raw(&srv.addr, &req("localhost:8080")).0, 200);
    let no_host = "GET /scene/f.jpg HTTP/1.1\r\nConnection: close\r\n\r\n";
    assert_eq!(raw(&srv.addr, no_host).0, 421);
    let post = "POST /scene/f.jpg HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 3\r\nConnection: close\r\n\r\nabc";
    assert_eq!(raw(&srv.addr, post).0, 405);
    // A body claimed far beyond any memory: refused at once, nothing allocated, server alive.
    let huge =
        "GET /scene/f.jpg HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 99999999999\r\n\r\n";
    let (status, head, _) = raw(&srv.addr, huge);
    assert_eq!(status, 413);
    assert!(head.to_ascii_lowercase().contains("connection: close"));
    let chunked = "GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: chunked\r\n\r\n";
    assert_eq!(raw(&srv.addr, chunked).0, 413);
    assert_eq!(get(&srv.addr, "/").0, 200);
}

#[test]
fn files_are_streamed_whole_with_safe_headers() {
    let srv = start();
    let (status, head, body) = get(&srv.addr, "/scene/big.bin");
    assert_eq!(status, 200);
    assert!(
        head.contains(&format!("content-length: {}", 8 << 20)),
        "{head}"
    );
    assert!(body == big(), "the 8 MiB file arrives intact");
    let (_, head, body) = raw(
        &srv.addr,
        "HEAD /scene/big.bin HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n",
    );
    assert!(head.contains(&format!("content-length: {}", 8 << 20)) && body.is_empty());
    let (_, head, _) = get(&srv.addr, "/scene/page.html");
    let head = head.to_ascii_lowercase();
    assert!(head.contains("content-disposition: attachment"), "{head}");
    assert!(head.contains("sandbox"), "{head}");
    let (_, head, _) = get(&srv.addr, "/");
    assert!(head.contains("frame-ancestors 'none'"), "{head}");
    // The models folder is served as data, for the page's learned matcher.
    let (status, head, body) = get(&srv.addr, "/models/xfeat/xfeat.pt");
    assert_eq!((status, body.as_slice()), (200, &b"weights"[..]));
    assert!(head.to_ascii_lowercase().contains("sandbox"), "{head}");
    assert_eq!(get(&srv.addr, "/models/../secret.txt").0, 404);
}

/// Opens `n` sockets that each do `stall` and then wait: they must hold nothing.
fn stalled(addr: &str, n: usize, stall: &str) -> Vec<TcpStream> {
    (0..n)
        .map(|_| {
            let mut s = TcpStream::connect(addr).unwrap();
            s.write_all(stall.as_bytes()).unwrap();
            s
        })
        .collect()
}

#[test]
fn slow_and_silent_clients_hold_nothing() {
    let srv = start();
    let mut held = stalled(
        &srv.addr,
        8,
        "GET /scene/f.jpg HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 100\r\n\r\n",
    );
    held.extend(stalled(
        &srv.addr,
        8,
        "GET /scene/f.jpg HTTP/1.1\r\nHost: 12",
    ));
    // Slow readers: ask for 8 MiB and never read it.
    held.extend(stalled(
        &srv.addr,
        8,
        "GET /scene/big.bin HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n",
    ));
    std::thread::sleep(Duration::from_millis(200));
    let t = Instant::now();
    assert_eq!(get(&srv.addr, "/scene/f.jpg").0, 200);
    assert!(
        t.elapsed() < Duration::from_secs(2),
        "answered beside 24 stalled clients"
    );
    // The half-sent heads are dropped after the header timeout (1 s here).
    let t = Instant::now();
    for s in &mut held[8..16] {
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut buf = Vec::new();
        let _ = s.read_to_end(&mut buf);
    }
    assert!(
        t.elapsed() < Duration::from_secs(4),
        "slow heads closed after {:?}",
        t.elapsed()
    );
}

#[test]
fn many_clients_at_once() {
    let srv = start();
    let addr = srv.addr.clone();
    let threads: Vec<_> = (0..48)
        .map(|i| {
            let addr = addr.clone();
            std::thread::spawn(move || {
                let path = if i % 2 == 0 { "/scene/f.jpg" } else { "/" };
                get(&addr, path)
            })
        })
        .collect();
    for t in threads {
        let (status, _, body) = t.join().unwrap();
        assert_eq!(status, 200);
        assert!(!body.is_empty());
    }
    // Keep-alive: two requests on one connection.
    let two = "GET /scene/f.jpg HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\nGET / HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n";
    let (status, _, rest) = raw(&srv.addr, two);
    assert_eq!(status, 200);
    assert!(
        String::from_utf8_lossy(&rest).contains("HTTP/1.1 200"),
        "second answer on the same connection"
    );
}

#[test]
fn a_folder_without_the_app_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let err = serve(dir.path(), None, None, "127.0.0.1", 0, LIMITS, |_| {}).unwrap_err();
    assert!(err.contains("no index.html"), "{err}");
    assert!(Path::new(dir.path()).exists());
}
