//! `uavloc serve`: the web app (`index.html`, `www/`, `pkg/`), a scene folder under `/scene/`
//! and the models folder (XFeat's weights) under `/models/`, on loopback by default. GET and HEAD only, no request bodies; files are streamed;
//! slow or idle clients are timed out and connections are capped, so no client can hold the
//! server. What may be served, to which `Host`, with which headers: [`site`].

pub mod site;

use std::convert::Infallible;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use bytes::Bytes;
use futures_util::TryStreamExt;
use http_body_util::{BodyExt, Full, StreamBody, combinators::BoxBody};
use hyper::body::{Frame, Incoming};
use hyper::{Method, Request, Response, StatusCode, header};
use hyper_util::rt::{TokioIo, TokioTimer};
pub use site::{Site, mime};
use tokio::net::TcpListener;
use tokio::sync::Semaphore;

/// How long and how many: the server's bounds on its clients.
#[derive(Clone, Copy, Debug)]
pub struct Limits {
    /// A request's head must arrive within this (slow-loris clients are dropped).
    pub header_timeout: Duration,
    /// A connection that neither reads nor writes for this long is closed (idle keep-alive
    /// connections, clients that stop reading a response).
    pub io_timeout: Duration,
    /// Connections served at once; more wait in the kernel's backlog.
    pub max_connections: usize,
    /// The largest request head, in bytes.
    pub max_head_bytes: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            header_timeout: Duration::from_secs(10),
            io_timeout: Duration::from_secs(30),
            max_connections: 256,
            max_head_bytes: 16 * 1024,
        }
    }
}

type Body = BoxBody<Bytes, std::io::Error>;

/// Serves until the process ends; `on_ready` gets the URL once the socket is bound.
pub fn serve(
    app: &Path,
    scene: Option<&Path>,
    models: Option<&Path>,
    host: &str,
    port: u16,
    limits: Limits,
    on_ready: impl FnOnce(&str),
) -> Result<(), String> {
    for (file, hint) in [
        ("index.html", "run from the uavloc folder or pass --app"),
        (
            "pkg/uavloc.js",
            "build the wasm package first (scripts/demo.sh does)",
        ),
    ] {
        if !app.join(file).is_file() {
            return Err(format!("{}: no {file} here; {hint}", app.display()));
        }
    }
    let site = Arc::new(Site::new(app, scene, models, host)?);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the server's runtime: {e}"))?;
    rt.block_on(async move {
        let listener = TcpListener::bind((host, port))
            .await
            .map_err(|e| format!("cannot listen on {host}:{port}: {e}"))?;
        let addr = listener
            .local_addr()
            .map_or(format!("{host}:{port}"), |a| a.to_string());
        on_ready(&format!("http://{addr}/"));
        accept_loop(listener, site, limits).await
    })
}

async fn accept_loop(listener: TcpListener, site: Arc<Site>, limits: Limits) -> Result<(), String> {
    let slots = Arc::new(Semaphore::new(limits.max_connections));
    loop {
        let permit = slots.clone().acquire_owned().await.expect("never closed");
        let (stream, _) = match listener.accept().await {
            Ok(s) => s,
            // Out of file descriptors and the like: wait a little rather than spin or stop.
            Err(_) => {
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let site = site.clone();
        tokio::spawn(async move {
            let mut timed = tokio_io_timeout::TimeoutStream::new(stream);
            timed.set_read_timeout(Some(limits.io_timeout));
            timed.set_write_timeout(Some(limits.io_timeout));
            let io = TokioIo::new(Box::pin(timed));
            let service = hyper::service::service_fn(move |req| {
                let site = site.clone();
                async move { Ok::<_, Infallible>(answer(&site, &req).await) }
            });
            let _ = hyper::server::conn::http1::Builder::new()
                .timer(TokioTimer::new())
                .header_read_timeout(limits.header_timeout)
                .max_buf_size(limits.max_head_bytes.max(8192))
                .serve_connection(io, service)
                .await;
            drop(permit);
        });
    }
}

/// The response to one request. Nothing here reads the request's body: one that declares a body
/// is refused (413) and its connection closed, whatever length it claims.
async fn answer(site: &Site, req: &Request<Incoming>) -> Response<Body> {
    let host = req
        .headers()
        .get(header::HOST)
        .and_then(|h| h.to_str().ok());
    let has_body = req.headers().contains_key(header::TRANSFER_ENCODING)
        || req
            .headers()
            .get(header::CONTENT_LENGTH)
            .is_some_and(|v| v.as_bytes() != b"0");
    if !site.host_allowed(host) {
        return text(
            StatusCode::MISDIRECTED_REQUEST,
            "this server answers to localhost or an IP address only",
        );
    }
    if !matches!(*req.method(), Method::GET | Method::HEAD) {
        return text(StatusCode::METHOD_NOT_ALLOWED, "only GET and HEAD");
    }
    if has_body {
        return text(StatusCode::PAYLOAD_TOO_LARGE, "requests carry no body here");
    }
    let target = req.uri().path_and_query().map_or("/", |p| p.as_str());
    let Some(served) = site.resolve(target) else {
        return text(StatusCode::NOT_FOUND, "not found");
    };
    let file = match tokio::fs::File::open(&served.path).await {
        Ok(f) => f,
        Err(e) => return text(StatusCode::INTERNAL_SERVER_ERROR, &e.to_string()),
    };
    let stream = tokio_util::io::ReaderStream::new(file).map_ok(Frame::data);
    let mut resp = Response::new(StreamBody::new(stream).boxed());
    let h = resp.headers_mut();
    for (k, v) in site::headers(&served) {
        h.insert(k, v.parse().expect("ASCII header value"));
    }
    h.insert(header::CONTENT_LENGTH, served.len.into());
    resp
}

fn text(status: StatusCode, msg: &str) -> Response<Body> {
    let body = Full::new(Bytes::from(format!("{msg}\n")))
        .map_err(|never| match never {})
        .boxed();
    let mut resp = Response::new(body);
    *resp.status_mut() = status;
    let h = resp.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        "text/plain; charset=utf-8".parse().expect("ASCII"),
    );
    h.insert("X-Content-Type-Options", "nosniff".parse().expect("ASCII"));
    if status == StatusCode::PAYLOAD_TOO_LARGE {
        h.insert(header::CONNECTION, "close".parse().expect("ASCII"));
    }
    resp
}
