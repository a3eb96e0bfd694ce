//! The subset of the pickle VM that `torch.save` emits for a state dict (protocol 2, with the
//! protocol 4/5 framing opcodes): dicts of tensors rebuilt by `torch._utils._rebuild_tensor_v2`
//! from persistent storage ids. Anything else becomes an opaque value.

use std::collections::HashMap;

use crate::vggt::torch_zip::PtDtype;

/// Pickle values the state-dict subset needs.
#[derive(Clone)]
pub(crate) enum Val {
    Mark,
    None,
    Bool,
    Int(i64),
    Float,
    Str(String),
    Tuple(Vec<Val>),
    List(Vec<Val>),
    Dict(Vec<(Val, Val)>),
    Global(String),
    Storage(PtDtype, String),
    Tensor(Box<TensorRef>),
    Other,
}

#[derive(Clone)]
pub(crate) struct TensorRef {
    pub dtype: PtDtype,
    pub key: String,
    pub offset: usize,
    pub shape: Vec<usize>,
    pub stride: Vec<usize>,
}

fn ints(v: &Val) -> Result<Vec<usize>, String> {
    match v {
        Val::Tuple(items) | Val::List(items) => items
            .iter()
            .map(|x| match x {
                Val::Int(i) if *i >= 0 => Ok(*i as usize),
                _ => Err("tensor size/stride is not a tuple of non-negative ints".to_string()),
            })
            .collect(),
        _ => Err("tensor size/stride is not a tuple".into()),
    }
}

/// `REDUCE`: the callables that `torch.save` of a state dict uses.
fn reduce(func: Val, args: Val) -> Result<Val, String> {
    let Val::Global(name) = func else {
        return Ok(Val::Other);
    };
    let Val::Tuple(args) = args else {
        return Ok(Val::Other);
    };
    Ok(match name.as_str() {
        "collections.OrderedDict" => Val::Dict(Vec::new()),
        "torch._utils._rebuild_tensor_v2" | "torch._utils._rebuild_tensor" => {
            let (Some(Val::Storage(dtype, key)), Some(Val::Int(off)), Some(size), Some(stride)) =
                (args.first(), args.get(1), args.get(2), args.get(3))
            else {
                return Err("malformed _rebuild_tensor arguments".into());
            };
            Val::Tensor(Box::new(TensorRef {
                dtype: dtype.clone(),
                key: key.clone(),
                offset: (*off).max(0) as usize,
                shape: ints(size)?,
                stride: ints(stride)?,
            }))
        }
        "torch._utils._rebuild_parameter" => args.into_iter().next().unwrap_or(Val::Other),
        _ => Val::Other,
    })
}

fn storage_dtype(class: &str) -> PtDtype {
    match class {
        "torch.FloatStorage" => PtDtype::F32,
        "torch.HalfStorage" => PtDtype::F16,
        "torch.BFloat16Storage" => PtDtype::BF16,
        other => PtDtype::Other(other.trim_start_matches("torch.").to_string()),
    }
}

/// Most pickle values that memo references may copy in total.
const COPY_LIMIT: usize = 1 << 24;

/// Number of values in `v`, counting stops past `cap`.
fn nodes(v: &Val, cap: usize) -> usize {
    let children: &[Val] = match v {
        Val::Tuple(x) | Val::List(x) => x,
        Val::Dict(d) => {
            let mut n = 1;
            for (k, v) in d {
                n += nodes(k, cap) + nodes(v, cap);
                if n > cap {
                    break;
                }
            }
            return n;
        }
        _ => return 1,
    };
    let mut n = 1;
    for c in children {
        n += nodes(c, cap);
        if n > cap {
            break;
        }
    }
    n
}

/// Most values on the pickle stack or in its memo: a state dict needs a few thousand (torch
/// batches `SETITEMS` by 1000); a file of MARKs would otherwise take 48 bytes per input byte.
const STACK_LIMIT: usize = 1 << 16;
const MEMO_LIMIT: usize = 1 << 20;

/// Deepest nesting of containers: a state dict nests a handful (dict, tensor arguments, size
/// tuple); without a bound, building, flattening and dropping a deep value overflow the stack.
const DEPTH_LIMIT: usize = 32;

/// Fails when one of the items that go into a container nests deeper than the limit allows.
/// Each value is walked once per container it is put in, so this costs at most the limit times
/// the pickle's size.
fn shallow(items: &[Val], at: usize) -> Result<(), String> {
    match items.iter().any(|v| deeper_than(v, DEPTH_LIMIT - 1)) {
        true => Err(format!(
            "pickle nests containers deeper than {DEPTH_LIMIT} at byte {at}: not a state dict"
        )),
        false => Ok(()),
    }
}

/// Whether `v` nests containers deeper than `limit` (the recursion stops at `limit`).
fn deeper_than(v: &Val, limit: usize) -> bool {
    let children: Box<dyn Iterator<Item = &Val>> = match v {
        Val::Tuple(x) | Val::List(x) => Box::new(x.iter()),
        Val::Dict(d) => Box::new(d.iter().flat_map(|(k, v)| [k, v])),
        _ => return false,
    };
    limit == 0 || children.into_iter().any(|c| deeper_than(c, limit - 1))
}

/// Run the pickle, returning the root object.
pub(crate) fn unpickle(p: &[u8]) -> Result<Val, String> {
    let mut m = Machine {
        p,
        i: 0,
        stack: Vec::new(),
        memo: HashMap::new(),
        copied: 0,
    };
    loop {
        m.check_limits()?;
        match m.take(1)?[0] {
            b'.' => return m.pop(), // STOP
            op => m.step(op)?,
        }
    }
}

/// The pickle machine: the bytes and where it reads, its stack and memo, and how many values
/// the memo has copied so far.
struct Machine<'a> {
    p: &'a [u8],
    i: usize,
    stack: Vec<Val>,
    memo: HashMap<u64, Val>,
    copied: usize,
}

impl<'a> Machine<'a> {
    fn check_limits(&self) -> Result<(), String> {
        if self.copied > COPY_LIMIT {
            return Err("pickle expands beyond the size of a state dict".into());
        }
        if self.stack.len() > STACK_LIMIT || self.memo.len() > MEMO_LIMIT {
            return Err(format!(
                "pickle holds more than {STACK_LIMIT} values on its stack or {MEMO_LIMIT} in its memo at byte {}: not a state dict",
                self.i
            ));
        }
        Ok(())
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let p = self.p;
        let s = self
            .i
            .checked_add(n)
            .and_then(|e| p.get(self.i..e))
            .ok_or_else(eof)?;
        self.i += n;
        Ok(s)
    }

    fn u32(&mut self) -> Result<u32, String> {
        let s = self.take(4)?;
        Ok(u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    }

    fn line(&mut self) -> Result<String, String> {
        let rest = &self.p[self.i..];
        let end = rest.iter().position(|&c| c == b'\n').ok_or_else(eof)?;
        let s = String::from_utf8_lossy(&rest[..end]).into_owned();
        self.i += end + 1;
        Ok(s)
    }

    fn pop(&mut self) -> Result<Val, String> {
        self.stack
            .pop()
            .ok_or_else(|| "pickle stack underflow".to_string())
    }

    fn pop_mark(&mut self) -> Result<Vec<Val>, String> {
        let m = self
            .stack
            .iter()
            .rposition(|v| matches!(v, Val::Mark))
            .ok_or("pickle MARK missing")?;
        let items = self.stack.split_off(m + 1);
        self.stack.pop();
        Ok(items)
    }

    /// One opcode other than STOP.
    fn step(&mut self, op: u8) -> Result<(), String> {
        match op {
            0x80 => drop(self.take(1)?), // PROTO
            0x95 => drop(self.take(8)?), // FRAME
            b'(' | b'N' | 0x88 | 0x89 | b')' | b']' | b'}' | b'K' | b'M' | b'J' | 0x8a | b'G'
            | b'X' | 0x8c | b'B' | b'C' | 0x8e | b'c' => {
                let v = self.value(op)?;
                self.stack.push(v)
            }
            b'q' | b'r' | 0x94 => self.put(op)?,
            b'h' | b'j' => self.get(op)?,
            b't' | 0x85..=0x87 | b'l' | b'a' | b'e' | b's' | b'u' => self.container(op)?,
            0x93 | b'Q' | b'R' => {
                let v = self.object(op)?;
                self.stack.push(v)
            }
            // BUILD (the state of an OrderedDict / Parameter, not needed) and POP.
            b'b' | b'0' => drop(self.pop()?),
            other => return Err(format!("unsupported pickle opcode 0x{other:02x}")),
        }
        Ok(())
    }

    /// The value a constant, number, string or GLOBAL opcode pushes.
    fn value(&mut self, op: u8) -> Result<Val, String> {
        Ok(match op {
            b'(' => Val::Mark,
            b'N' => Val::None,
            0x88 | 0x89 => Val::Bool, // NEWTRUE / NEWFALSE
            b')' => Val::Tuple(vec![]),
            b']' => Val::List(vec![]),
            b'}' => Val::Dict(vec![]),
            b'K' => Val::Int(self.take(1)?[0] as i64), // BININT1
            b'M' => {
                let s = self.take(2)?;
                Val::Int(u16::from_le_bytes([s[0], s[1]]) as i64)
            }
            b'J' => Val::Int(self.u32()? as i32 as i64),
            0x8a => {
                // LONG1
                let n = self.take(1)?[0] as usize;
                let s = self.take(n)?;
                let mut v: i64 = 0;
                for (k, byte) in s.iter().enumerate().take(8) {
                    v |= (*byte as i64) << (8 * k);
                }
                if n > 0 && n < 8 && s[n - 1] & 0x80 != 0 {
                    v -= 1i64 << (8 * n);
                }
                Val::Int(v)
            }
            b'G' => {
                self.take(8)?;
                Val::Float
            }
            b'c' => {
                // GLOBAL "module\nname\n"
                let m = self.line()?;
                let n = self.line()?;
                Val::Global(format!("{m}.{n}"))
            }
            _ => {
                // BINUNICODE, SHORT_BINUNICODE, BINBYTES, SHORT_BINBYTES, BINBYTES8
                let n = match op {
                    0x8c | b'C' => self.take(1)?[0] as usize,
                    0x8e => {
                        let s = self.take(8)?;
                        u64::from_le_bytes([s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]])
                            as usize
                    }
                    _ => self.u32()? as usize,
                };
                let s = self.take(n)?;
                if op == b'X' || op == 0x8c {
                    Val::Str(String::from_utf8_lossy(s).into_owned())
                } else {
                    Val::Other
                }
            }
        })
    }

    /// BINPUT, LONG_BINPUT, MEMOIZE: the top of the stack into the memo.
    fn put(&mut self, op: u8) -> Result<(), String> {
        let (k, name) = match op {
            b'q' => (self.take(1)?[0] as u64, "BINPUT"),
            b'r' => (self.u32()? as u64, "LONG_BINPUT"),
            _ => (self.memo.len() as u64, "MEMOIZE"),
        };
        let v = self
            .stack
            .last()
            .ok_or_else(|| format!("{name} on empty stack"))?;
        self.copied += nodes(v, COPY_LIMIT);
        self.memo.insert(k, v.clone());
        Ok(())
    }

    /// BINGET, LONG_BINGET: a memo value onto the stack.
    fn get(&mut self, op: u8) -> Result<(), String> {
        let k = if op == b'h' {
            self.take(1)?[0] as u64
        } else {
            self.u32()? as u64
        };
        let v = self.memo.get(&k).ok_or("pickle memo key missing")?;
        // Memo references are copied: bound the total copied size (memo bombs).
        self.copied += nodes(v, COPY_LIMIT);
        if self.copied > COPY_LIMIT {
            return Err("pickle expands beyond the size of a state dict".into());
        }
        let v = v.clone();
        self.stack.push(v);
        Ok(())
    }

    /// Tuples, lists and dicts built or extended from the stack.
    fn container(&mut self, op: u8) -> Result<(), String> {
        let at = self.i;
        let items = match op {
            b't' | b'l' | b'e' | b'u' => self.pop_mark()?,
            0x85..=0x87 => {
                let n = (op - 0x84) as usize;
                let start = self
                    .stack
                    .len()
                    .checked_sub(n)
                    .ok_or("pickle stack underflow")?;
                self.stack.split_off(start)
            }
            b'a' => vec![self.pop()?],
            _ => {
                let v = self.pop()?;
                let k = self.pop()?;
                vec![k, v]
            }
        };
        shallow(&items, at)?;
        match op {
            b't' | 0x85..=0x87 => self.stack.push(Val::Tuple(items)),
            b'l' => self.stack.push(Val::List(items)),
            b'a' | b'e' => {
                if let Some(Val::List(l)) = self.stack.last_mut() {
                    l.extend(items);
                }
            }
            _ => {
                if let Some(Val::Dict(d)) = self.stack.last_mut() {
                    let mut it = items.into_iter();
                    while let (Some(k), Some(v)) = (it.next(), it.next()) {
                        d.push((k, v));
                    }
                }
            }
        }
        Ok(())
    }

    /// STACK_GLOBAL, BINPERSID and REDUCE: the object they make from the stack.
    fn object(&mut self, op: u8) -> Result<Val, String> {
        match op {
            0x93 => {
                let n = self.pop()?;
                let m = self.pop()?;
                match (m, n) {
                    (Val::Str(m), Val::Str(n)) => Ok(Val::Global(format!("{m}.{n}"))),
                    _ => Err("STACK_GLOBAL needs two strings".into()),
                }
            }
            b'Q' => {
                // BINPERSID: ('storage', storage_class, key, location, numel)
                let Val::Tuple(f) = self.pop()? else {
                    return Err("persistent id is not a tuple".into());
                };
                match (f.get(1), f.get(2)) {
                    (Some(Val::Global(class)), Some(Val::Str(key))) => {
                        Ok(Val::Storage(storage_dtype(class), key.clone()))
                    }
                    _ => Err("unrecognised storage persistent id".into()),
                }
            }
            _ => {
                let args = self.pop()?;
                let func = self.pop()?;
                reduce(func, args)
            }
        }
    }
}

fn eof() -> String {
    "pickle ends unexpectedly".to_string()
}

/// Flatten nested dicts into dotted names.
pub(crate) fn collect(prefix: &str, v: Val, out: &mut Vec<(String, TensorRef)>) {
    if let Val::Dict(items) = v {
        for (k, v) in items {
            let k = match k {
                Val::Str(s) => s,
                Val::Int(i) => i.to_string(),
                _ => continue,
            };
            let name = if prefix.is_empty() {
                k
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                Val::Tensor(t) => out.push((name, *t)),
                d @ Val::Dict(_) => collect(&name, d, out),
                _ => {}
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `{"a": {"a": … {} …}}` nested `depth` times, as protocol-2 opcodes.
    fn nested_dicts(depth: usize) -> Vec<u8> {
        let mut p = vec![0x80, 2];
        for _ in 0..depth {
            p.extend_from_slice(b"}\x8c\x01a"); // EMPTY_DICT, SHORT_BINUNICODE "a"
        }
        p.push(b'}');
        p.extend(std::iter::repeat_n(b's', depth)); // SETITEM back up
        p.push(b'.');
        p
    }

    #[test]
    fn shallow_dicts_unpickle() {
        let Val::Dict(d) = unpickle(&nested_dicts(5)).ok().unwrap() else {
            panic!("not a dict")
        };
        assert_eq!(d.len(), 1);
    }

    #[test]
    fn deep_nesting_is_an_error_not_a_stack_overflow() {
        let err = unpickle(&nested_dicts(20_000)).err().unwrap();
        assert!(err.contains("deeper than 32"), "{err}");
    }

    #[test]
    fn a_file_of_marks_is_refused_early() {
        let mut p = vec![0x80, 2];
        p.extend(std::iter::repeat_n(b'(', 40 << 20));
        p.push(b'.');
        let err = unpickle(&p).err().unwrap();
        assert!(err.contains("stack"), "{err}");
    }

    #[test]
    fn memo_copies_are_bounded() {
        // A list of 1000 items put in the memo, then fetched 1 000 000 times.
        let mut p = vec![0x80, 2, b']', b'('];
        p.extend(std::iter::repeat_n(b'N', 1000));
        p.extend_from_slice(b"eq\x00");
        for _ in 0..1_000_000 {
            p.extend_from_slice(b"h\x000"); // BINGET 0, POP
        }
        p.push(b'.');
        let err = unpickle(&p).err().unwrap();
        assert!(err.contains("expands"), "{err}");
    }
}
