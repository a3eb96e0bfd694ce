//! Reader of a PyTorch `torch.save` checkpoint (zip container) held in memory.
//!
//! pytorch-reader 0.22.1 resolves tensor storages only when it opens a *file*
//! (`PytorchReader::from_reader` accepts a plain pickle, without storages), which rules it out
//! for bytes in a browser. This module reads the zip's central directory (stored entries,
//! zip64 included), runs the small subset of the pickle VM (`pickle.rs`) that `torch.save` emits for a state
//! dict, and returns tensor views borrowing the storages' bytes.

use std::collections::HashMap;

use crate::vggt::pickle::{collect, unpickle};

/// Element type of a storage, from its pickled class (`torch.FloatStorage`, ...).
#[derive(Debug, Clone, PartialEq)]
pub enum PtDtype {
    F32,
    F16,
    BF16,
    /// Any other storage class, by name (reported as unsupported when read).
    Other(String),
}

/// One tensor of the state dict.
pub struct PtTensor<'a> {
    pub dtype: PtDtype,
    pub shape: Vec<usize>,
    stride: Vec<usize>,
    offset: usize,
    storage: &'a [u8],
}

impl PtTensor<'_> {
    /// Row-major little-endian bytes of the tensor (gathered if it is a strided view).
    pub fn bytes(&self, width: usize) -> Result<Vec<u8>, String> {
        let n: usize = self.shape.iter().product();
        if n == 0 {
            return Ok(Vec::new());
        }
        if self.stride.len() != self.shape.len() {
            return Err("stride and size ranks differ".into());
        }
        // element index of the view's last element, checked against the storage length
        let last = self
            .shape
            .iter()
            .zip(&self.stride)
            .try_fold(self.offset, |acc, (d, s)| {
                (d - 1).checked_mul(*s)?.checked_add(acc)
            });
        let fits = last
            .and_then(|l| l.checked_add(1)?.checked_mul(width))
            .is_some_and(|end| end <= self.storage.len());
        if !fits {
            return Err(format!(
                "storage of {} bytes is too short for the view",
                self.storage.len()
            ));
        }
        let mut out = Vec::with_capacity(n * width);
        let mut idx = vec![0usize; self.shape.len()];
        for _ in 0..n {
            let e = self.offset
                + idx
                    .iter()
                    .zip(&self.stride)
                    .map(|(i, s)| i * s)
                    .sum::<usize>();
            out.extend_from_slice(&self.storage[e * width..(e + 1) * width]);
            for d in (0..idx.len()).rev() {
                idx[d] += 1;
                if idx[d] < self.shape[d] {
                    break;
                }
                idx[d] = 0;
            }
        }
        Ok(out)
    }
}

/// `len` bytes at `o`, without overflowing on hostile offsets.
fn at(b: &[u8], o: usize, len: usize) -> Result<&[u8], String> {
    o.checked_add(len)
        .and_then(|e| b.get(o..e))
        .ok_or_else(|| "zip structure runs past the end of the file (truncated?)".to_string())
}

fn u16_at(b: &[u8], o: usize) -> Result<u64, String> {
    at(b, o, 2).map(|s| u16::from_le_bytes([s[0], s[1]]) as u64)
}

fn u32_at(b: &[u8], o: usize) -> Result<u64, String> {
    at(b, o, 4).map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]) as u64)
}

fn u64_at(b: &[u8], o: usize) -> Result<u64, String> {
    at(b, o, 8).map(|s| u64::from_le_bytes([s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]]))
}

const SIG_CENTRAL: [u8; 4] = [0x50, 0x4b, 0x01, 0x02];
const SIG_LOCAL: [u8; 4] = [0x50, 0x4b, 0x03, 0x04];

/// Stored (uncompressed) entries of a zip: name -> bytes.
fn zip_entries(b: &[u8]) -> Result<HashMap<String, &[u8]>, String> {
    let start = b.len().saturating_sub(22 + 65535);
    let eocd = (start..b.len().saturating_sub(21))
        .rev()
        .find(|&i| b[i..i + 4] == [0x50, 0x4b, 0x05, 0x06])
        .ok_or("zip end-of-central-directory record not found (truncated file?)")?;
    let (mut count, mut cd_off) = (u16_at(b, eocd + 10)?, u32_at(b, eocd + 16)?);
    if count == 0xFFFF || cd_off == 0xFFFF_FFFF {
        // zip64: the locator sits right before the classic record
        let loc = eocd.checked_sub(20).ok_or("zip64 locator missing")?;
        if b[loc..loc + 4] != [0x50, 0x4b, 0x06, 0x07] {
            return Err("zip64 locator missing".into());
        }
        let rec = usize::try_from(u64_at(b, loc + 8)?).map_err(|_| "zip64 offset out of range")?;
        if at(b, rec, 4)? != [0x50, 0x4b, 0x06, 0x06] {
            return Err("zip64 end-of-central-directory record not found".into());
        }
        count = u64_at(b, rec + 32)?;
        cd_off = u64_at(b, rec + 48)?;
    }
    let mut out = HashMap::new();
    let mut p = usize::try_from(cd_off).map_err(|_| "zip offset out of range".to_string())?;
    for _ in 0..count {
        if at(b, p, 4)? != SIG_CENTRAL {
            return Err("corrupt zip central directory".into());
        }
        let method = u16_at(b, p + 10)?;
        let mut size = u32_at(b, p + 24)?;
        let csize = u32_at(b, p + 20)?;
        let (nl, el, cl) = (
            u16_at(b, p + 28)? as usize,
            u16_at(b, p + 30)? as usize,
            u16_at(b, p + 32)? as usize,
        );
        let mut local = u32_at(b, p + 42)?;
        let name = at(b, p + 46, nl)?;
        let name = String::from_utf8_lossy(name).into_owned();
        // zip64 extra field (id 1): the 64-bit values of the fields set to 0xFFFFFFFF, in order
        let mut e = p + 46 + nl;
        let e_end = e + el;
        while e + 4 <= e_end {
            let (id, len) = (u16_at(b, e)?, u16_at(b, e + 2)? as usize);
            if id == 1 {
                let mut q = e + 4;
                if size == 0xFFFF_FFFF {
                    size = u64_at(b, q)?;
                    q += 8;
                }
                if csize == 0xFFFF_FFFF {
                    q += 8;
                }
                if local == 0xFFFF_FFFF {
                    local = u64_at(b, q)?;
                }
            }
            e += 4 + len;
        }
        if method != 0 {
            return Err(format!(
                "zip entry `{name}` is compressed (method {method}); torch.save stores entries uncompressed"
            ));
        }
        let l = usize::try_from(local).map_err(|_| "zip offset out of range".to_string())?;
        if at(b, l, 4)? != SIG_LOCAL {
            return Err(format!("corrupt local header of zip entry `{name}`"));
        }
        let data = l + 30 + u16_at(b, l + 26)? as usize + u16_at(b, l + 28)? as usize;
        let size = usize::try_from(size).map_err(|_| "zip entry too large".to_string())?;
        let bytes = at(b, data, size).map_err(|_| {
            format!("zip entry `{name}` runs past the end of the file (truncated?)")
        })?;
        out.insert(name, bytes);
        p += 46 + nl + el + cl;
    }
    Ok(out)
}

/// Parse a `torch.save` zip: tensor name -> view.
pub fn read_state_dict(bytes: &[u8]) -> Result<HashMap<String, PtTensor<'_>>, String> {
    let entries = zip_entries(bytes)?;
    let (pkl_name, pkl) = entries
        .iter()
        .find(|(n, _)| n.ends_with("/data.pkl") || n.as_str() == "data.pkl")
        .ok_or("no data.pkl in the zip (not a torch.save checkpoint)")?;
    let root = pkl_name.strip_suffix("data.pkl").unwrap_or("");
    if let Some(order) = entries.get(&format!("{root}byteorder"))
        && order.trim_ascii() != b"little"
    {
        return Err("big-endian checkpoints are not supported".into());
    }
    let mut refs = Vec::new();
    collect("", unpickle(pkl)?, &mut refs);
    let mut out = HashMap::new();
    for (name, t) in refs {
        let storage = entries
            .get(&format!("{root}data/{}", t.key))
            .ok_or_else(|| format!("storage `{}` of tensor `{name}` is missing", t.key))?;
        out.insert(
            name,
            PtTensor {
                dtype: t.dtype,
                shape: t.shape,
                stride: t.stride,
                offset: t.offset,
                storage,
            },
        );
    }
    Ok(out)
}
