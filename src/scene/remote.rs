//! Files on web servers: a tile or a WMS image fetched whole (natively; the page's worker fetches
//! those itself), and an orthophoto read by range requests ([`HttpFile`]), natively with ureq and
//! in the page through the worker's synchronous requests (`self.uavlocHttp`, www/worker.js).

/// The largest file read by range requests (only the parts a window needs are fetched).
const MAX_REMOTE_BYTES: u64 = 64 << 30;

/// A file on a web server read by range requests (a Cloud-Optimized GeoTIFF): its size from a
/// first one-byte request, then `Range: bytes=a-b` for each run of blocks the reader needs. A
/// server that ignores ranges (answers 200) is refused: the file would be sent whole each time.
pub struct HttpFile {
    url: String,
    size: u64,
    #[cfg(not(target_arch = "wasm32"))]
    agent: ureq::Agent,
}

/// What a range request brought: its status, the total size its `Content-Range` names (when the
/// client may read that header), and its body.
struct Answer {
    status: u16,
    total: Option<u64>,
    body: Vec<u8>,
}

impl HttpFile {
    /// Opens `url`: the first range request checks that the server honours ranges and gives the
    /// size (from `Content-Range`, or, where a page may not read that header of another site,
    /// from a `HEAD` request's `Content-Length`).
    pub fn open(url: &str) -> Result<HttpFile, String> {
        let mut f = HttpFile {
            url: url.into(),
            size: 0,
            #[cfg(not(target_arch = "wasm32"))]
            agent: agent(),
        };
        let first = f.range(0, 1)?;
        let total = match first.total {
            Some(t) => t,
            None => f.content_length()?,
        };
        if total > MAX_REMOTE_BYTES {
            return Err(format!(
                "{url}: {total} bytes is over the {} GiB limit",
                MAX_REMOTE_BYTES >> 30
            ));
        }
        f.size = total;
        Ok(f)
    }

    /// A `206 Partial Content` answer for `start..start + len`.
    fn range(&self, start: u64, len: u64) -> Result<Answer, String> {
        let url = &self.url;
        let a = self.request(start, start + len - 1)?;
        if a.status != 206 {
            return Err(format!(
                "{url}: the server answered a range request with HTTP {} instead of 206; \
                 download the file and give it as a file",
                a.status
            ));
        }
        Ok(a)
    }
}

/// The `total` of a `Content-Range: bytes a-b/total` header.
fn content_range_total(header: Option<&str>) -> Option<u64> {
    header?.rsplit('/').next()?.trim().parse().ok()
}

impl super::geotiff::ByteSource for HttpFile {
    fn size(&self) -> u64 {
        self.size
    }

    fn read_at(&self, start: u64, len: usize) -> Result<Vec<u8>, String> {
        let bytes = self.range(start, len as u64)?.body;
        if bytes.len() != len {
            return Err(format!(
                "{}: asked for bytes {start}..{}, got {}",
                self.url,
                start + len as u64,
                bytes.len()
            ));
        }
        Ok(bytes)
    }
}

/// The native http(s) client: 10 s to connect, 60 s a request, 3 redirects.
#[cfg(not(target_arch = "wasm32"))]
fn agent() -> ureq::Agent {
    use std::time::Duration;
    ureq::builder()
        .timeout_connect(Duration::from_secs(10))
        .timeout(Duration::from_secs(60))
        .redirects(3)
        .build()
}

/// A failed request in one line: the status that is not 2xx, or the transport's error.
#[cfg(not(target_arch = "wasm32"))]
fn ureq_error(e: ureq::Error) -> String {
    match e {
        ureq::Error::Status(code, r) => format!("HTTP {code} {}", r.status_text()),
        ureq::Error::Transport(t) => t.to_string(),
    }
}

/// GETs `url` (a tile, a WMS GetMap) natively: 10 s to connect, 60 s in all, at most `limit`
/// bytes; an answer other than 2xx is an error naming its status.
#[cfg(not(target_arch = "wasm32"))]
pub fn http_get(url: &str, limit: u64) -> Result<Vec<u8>, String> {
    use std::io::Read;
    let r = agent().get(url).call().map_err(ureq_error)?;
    let mut bytes = Vec::new();
    r.into_reader()
        .take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| format!("{url}: {e}"))?;
    if bytes.len() as u64 > limit {
        return Err(format!("{url}: the answer is over {limit} bytes"));
    }
    Ok(bytes)
}

#[cfg(not(target_arch = "wasm32"))]
impl HttpFile {
    /// `Range: bytes=first-last` (the body read up to one byte more than asked).
    fn request(&self, first: u64, last: u64) -> Result<Answer, String> {
        use std::io::Read;
        let url = &self.url;
        let r = self
            .agent
            .get(url)
            .set("Range", &format!("bytes={first}-{last}"))
            .call()
            .map_err(|e| format!("{url}: {}", ureq_error(e)))?;
        let status = r.status();
        let total = content_range_total(r.header("Content-Range"));
        let mut body = Vec::new();
        r.into_reader()
            .take(last - first + 2)
            .read_to_end(&mut body)
            .map_err(|e| format!("{url}: {e}"))?;
        Ok(Answer {
            status,
            total,
            body,
        })
    }

    fn content_length(&self) -> Result<u64, String> {
        Err(format!(
            "{}: the answer to a range request has no Content-Range size",
            self.url
        ))
    }
}

/// In the page: the worker's `self.uavlocHttp(method, url, first, last)`, a synchronous
/// XMLHttpRequest (which a worker may make) returning `{status, contentRange, contentLength,
/// body}`; it throws when the request fails (network, CORS).
#[cfg(target_arch = "wasm32")]
impl HttpFile {
    fn call(&self, method: &str, first: u64, last: u64) -> Result<wasm_bindgen::JsValue, String> {
        use js_sys::{Function, Reflect};
        use wasm_bindgen::{JsCast, JsValue};
        let url = &self.url;
        let hook = Reflect::get(&js_sys::global(), &"uavlocHttp".into())
            .ok()
            .and_then(|f| f.dyn_into::<Function>().ok())
            .ok_or_else(|| {
                format!(
                    "{url}: an orthophoto on a web server is read by the app's worker \
                     (www/worker.js); here, give the file itself"
                )
            })?;
        let args = js_sys::Array::of4(
            &method.into(),
            &url.as_str().into(),
            &JsValue::from_f64(first as f64),
            &JsValue::from_f64(last as f64),
        );
        hook.apply(&JsValue::NULL, &args).map_err(|e| {
            let why = e
                .dyn_ref::<js_sys::Error>()
                .map(|e| String::from(e.message()))
                .or_else(|| e.as_string())
                .unwrap_or_else(|| format!("{e:?}"));
            format!("{url}: {why}")
        })
    }

    fn field(answer: &wasm_bindgen::JsValue, key: &str) -> wasm_bindgen::JsValue {
        js_sys::Reflect::get(answer, &key.into()).unwrap_or(wasm_bindgen::JsValue::NULL)
    }

    fn request(&self, first: u64, last: u64) -> Result<Answer, String> {
        let a = self.call("GET", first, last)?;
        let header = Self::field(&a, "contentRange").as_string();
        Ok(Answer {
            status: Self::field(&a, "status").as_f64().unwrap_or(0.0) as u16,
            total: content_range_total(header.as_deref()),
            body: js_sys::Uint8Array::new(&Self::field(&a, "body")).to_vec(),
        })
    }

    fn content_length(&self) -> Result<u64, String> {
        let a = self.call("HEAD", 0, 0)?;
        Self::field(&a, "contentLength")
            .as_string()
            .and_then(|v| v.trim().parse().ok())
            .ok_or_else(|| {
                format!(
                    "{}: the server gives neither a Content-Range size the page may read nor a \
                     Content-Length",
                    self.url
                )
            })
    }
}
