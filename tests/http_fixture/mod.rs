//! A one-connection-at-a-time HTTP/1.1 server on a free port for the tests that fetch over
//! http (a COG's range requests, a WMS's GetMap): each request's target and headers go to a
//! handler, whose answer is sent with `Connection: close`.
#![allow(dead_code)] // each test crate that includes it uses a part

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::net::TcpListener;

/// A request: its target (path and query) and its headers, names in lower case.
pub struct Request {
    pub target: String,
    pub headers: HashMap<String, String>,
}

/// An answer: status line text ("200 OK"), content type, further header lines, body.
pub struct Response {
    pub status: &'static str,
    pub content_type: &'static str,
    pub headers: Vec<String>,
    pub body: Vec<u8>,
}

/// Serves `handle` until the test ends; returns `http://127.0.0.1:PORT`.
pub fn serve(handle: impl Fn(&Request) -> Response + Send + 'static) -> String {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    std::thread::spawn(move || {
        for stream in listener.incoming() {
            let Ok(mut stream) = stream else { continue };
            let mut reader = BufReader::new(stream.try_clone().unwrap());
            let mut line = String::new();
            reader.read_line(&mut line).unwrap();
            let mut headers = HashMap::new();
            loop {
                let mut header = String::new();
                if reader.read_line(&mut header).unwrap() <= 2 {
                    break;
                }
                if let Some((k, v)) = header.split_once(':') {
                    headers.insert(k.trim().to_ascii_lowercase(), v.trim().to_string());
                }
            }
            let target = line.split_whitespace().nth(1).unwrap_or("").to_string();
            let r = handle(&Request { target, headers });
            let extra: String = r.headers.iter().map(|h| format!("{h}\r\n")).collect();
            let head = format!(
                "HTTP/1.1 {}\r\nContent-Type: {}\r\n{extra}Content-Length: {}\r\nConnection: close\r\n\r\n",
                r.status,
                r.content_type,
                r.body.len()
            );
            let _ = stream
                .write_all(head.as_bytes())
                .and_then(|_| stream.write_all(&r.body));
        }
    });
    format!("http://127.0.0.1:{port}")
}
