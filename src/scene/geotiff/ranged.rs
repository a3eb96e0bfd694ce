//! Random access to a GeoTIFF's bytes, so that a Cloud-Optimized GeoTIFF on a web server is read
//! by range requests: the decoder sees `Read + Seek`, and only the blocks it touches (the
//! headers, then the chunks of the window it decodes) are fetched, each missing run of blocks in
//! one request.

use std::collections::HashMap;
use std::io::{self, Read, Seek, SeekFrom};

/// Bytes read at any offset: a file in memory, or an http(s) URL read by range
/// requests (`scene::HttpFile`).
pub trait ByteSource {
    /// The file's length in bytes.
    fn size(&self) -> u64;
    /// `len` bytes from `start` (the caller keeps inside [`ByteSource::size`]); the error names
    /// the problem in one line.
    fn read_at(&self, start: u64, len: usize) -> Result<Vec<u8>, String>;
    /// All the bytes, when they are in memory (read in place, not through the cache).
    fn in_memory(&self) -> Option<&[u8]> {
        None
    }
}

impl ByteSource for &[u8] {
    fn size(&self) -> u64 {
        self.len() as u64
    }

    fn in_memory(&self) -> Option<&[u8]> {
        Some(self)
    }

    fn read_at(&self, start: u64, len: usize) -> Result<Vec<u8>, String> {
        let s = usize::try_from(start).map_err(|e| e.to_string())?;
        self.get(s..s.saturating_add(len))
            .map(<[u8]>::to_vec)
            .ok_or_else(|| format!("bytes {s}..{} are past the end", s + len))
    }
}

/// Unit of fetching and caching: a chunk is fetched as the run of blocks that holds it.
const BLOCK: u64 = 4 * 1024;
/// The first request: a COG's headers and chunk tables (GDAL writes them first) fit in it.
const HEAD: u64 = 16 * 1024;

/// A `Read + Seek` view of a [`ByteSource`] with a block cache, and an optional two-byte patch
/// laid over the bytes (see `relabelled_grey` in the parent module).
pub(super) struct Ranged<'a> {
    src: &'a dyn ByteSource,
    len: u64,
    pos: u64,
    blocks: HashMap<u64, Vec<u8>>,
    pub(super) patch: Option<(u64, [u8; 2])>,
    /// Requests made so far (the first one is the head).
    requests: u64,
}

impl<'a> Ranged<'a> {
    pub(super) fn new(src: &'a dyn ByteSource) -> Ranged<'a> {
        Ranged {
            src,
            len: src.size(),
            pos: 0,
            blocks: HashMap::new(),
            patch: None,
            requests: 0,
        }
    }

    pub(super) fn len(&self) -> u64 {
        self.len
    }

    /// The same source and cache at offset 0 (the cache moves to the copy).
    pub(super) fn take(&mut self) -> Ranged<'a> {
        Ranged {
            src: self.src,
            len: self.len,
            pos: 0,
            blocks: std::mem::take(&mut self.blocks),
            patch: self.patch,
            requests: self.requests,
        }
    }

    /// `n` bytes at `at`, the position left where it was; None past the end, an error when the
    /// source fails.
    pub(super) fn bytes_at(&mut self, at: u64, n: usize) -> Result<Option<Vec<u8>>, String> {
        match at.checked_add(n as u64) {
            Some(end) if end <= self.len => {}
            _ => return Ok(None),
        }
        let back = std::mem::replace(&mut self.pos, at);
        let mut out = vec![0; n];
        let read = self.read_exact(&mut out);
        self.pos = back;
        read.map_err(|e| e.to_string())?;
        Ok(Some(out))
    }

    /// Fetches the blocks of `start..end` not held yet, one request per missing run.
    fn ensure(&mut self, start: u64, end: u64) -> io::Result<()> {
        if self.requests == 0 && start < HEAD {
            return self.fetch_run(0, end.max(HEAD.min(self.len)));
        }
        self.fetch_run(start, end)
    }

    fn fetch_run(&mut self, start: u64, end: u64) -> io::Result<()> {
        let (first, last) = (start / BLOCK, (end - 1) / BLOCK);
        let mut b = first;
        while b <= last {
            if self.blocks.contains_key(&b) {
                b += 1;
                continue;
            }
            let run = (b..=last)
                .take_while(|k| !self.blocks.contains_key(k))
                .count() as u64;
            let from = b * BLOCK;
            let to = ((b + run) * BLOCK).min(self.len);
            let bytes = self
                .src
                .read_at(from, (to - from) as usize)
                .map_err(io::Error::other)?;
            if bytes.len() as u64 != to - from {
                return Err(io::Error::other(format!(
                    "asked for bytes {from}..{to}, got {}",
                    bytes.len()
                )));
            }
            self.requests += 1;
            for (k, chunk) in bytes.chunks(BLOCK as usize).enumerate() {
                self.blocks.insert(b + k as u64, chunk.to_vec());
            }
            b += run;
        }
        Ok(())
    }
}

impl Read for Ranged<'_> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if self.pos >= self.len || buf.is_empty() {
            return Ok(0);
        }
        let n = (buf.len() as u64).min(self.len - self.pos);
        let (start, end) = (self.pos, self.pos + n);
        if let Some(all) = self.src.in_memory() {
            buf[..n as usize].copy_from_slice(&all[start as usize..end as usize]);
        } else {
            self.copy_cached(start, end, buf)?;
        }
        if let Some((p, bytes)) = self.patch {
            for (i, &v) in bytes.iter().enumerate() {
                let q = p + i as u64;
                if (start..end).contains(&q) {
                    buf[(q - start) as usize] = v;
                }
            }
        }
        self.pos = end;
        Ok(n as usize)
    }
}

impl Ranged<'_> {
    fn copy_cached(&mut self, start: u64, end: u64, buf: &mut [u8]) -> io::Result<()> {
        self.ensure(start, end)?;
        let mut at = start;
        while at < end {
            let (b, off) = (at / BLOCK, (at % BLOCK) as usize);
            let block = &self.blocks[&b];
            let take = (block.len() - off).min((end - at) as usize);
            let dst = (at - start) as usize;
            buf[dst..dst + take].copy_from_slice(&block[off..off + take]);
            at += take as u64;
        }
        Ok(())
    }
}

impl Seek for Ranged<'_> {
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        let target = match to {
            SeekFrom::Start(p) => Some(p),
            SeekFrom::End(d) => self.len.checked_add_signed(d),
            SeekFrom::Current(d) => self.pos.checked_add_signed(d),
        };
        self.pos = target
            .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "seek before the start"))?;
        Ok(self.pos)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bytes fetched so far: the cache holds every block fetched.
    fn held(r: &Ranged) -> u64 {
        r.blocks.values().map(|b| b.len() as u64).sum()
    }

    /// A source that is not in memory, as a server is.
    struct Remote(Vec<u8>);

    impl ByteSource for Remote {
        fn size(&self) -> u64 {
            self.0.len() as u64
        }

        fn read_at(&self, start: u64, len: usize) -> Result<Vec<u8>, String> {
            (&self.0[..]).read_at(start, len)
        }
    }

    #[test]
    fn reads_across_blocks_with_one_request_per_missing_run() {
        let data: Vec<u8> = (0..100_000u32).map(|i| (i % 251) as u8).collect();
        let remote = Remote(data.clone());
        let mut r = Ranged::new(&remote);
        // The first request is the head.
        assert_eq!(r.bytes_at(10, 2).unwrap().unwrap(), data[10..12]);
        assert_eq!((r.requests, held(&r)), (1, HEAD));
        r.seek(SeekFrom::Start(30_000)).unwrap();
        let mut buf = vec![0; 10_000];
        r.read_exact(&mut buf).unwrap();
        assert_eq!(buf, data[30_000..40_000]);
        // Blocks 7..=9 (28 672..40 960) in one request.
        assert_eq!((r.requests, held(&r)), (2, HEAD + 3 * BLOCK));
        // Held blocks are not fetched again; the gap and the tail are, in one request each.
        assert_eq!(r.bytes_at(20_000, 80_000).unwrap().unwrap(), data[20_000..]);
        assert_eq!(r.requests, 4);
        assert_eq!(r.bytes_at(99_999, 2), Ok(None));
    }

    #[test]
    fn the_patch_overlays_the_bytes() {
        let data = vec![7u8; 40_000];
        let bytes = &data[..];
        let mut r = Ranged::new(&bytes);
        r.patch = Some((20_000, [1, 0]));
        assert_eq!(r.bytes_at(19_999, 4).unwrap().unwrap(), [7, 1, 0, 7]);
        assert_eq!(r.bytes_at(20_001, 1).unwrap().unwrap(), [0]);
    }
}
