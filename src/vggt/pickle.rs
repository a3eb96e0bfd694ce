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
    let mut stack: Vec<Val> = Vec::new();
    let mut memo: HashMap<u64, Val> = HashMap::new();
    let mut copied = 0usize;
    let mut i = 0usize;
    let eof = || "pickle ends unexpectedly".to_string();
    let take = |i: &mut usize, n: usize| -> Result<&[u8], String> {
        let s = i
            .checked_add(n)
            .and_then(|e| p.get(*i..e))
            .ok_or_else(eof)?;
        *i += n;
        Ok(s)
    };
    let pop = |stack: &mut Vec<Val>| {
        stack
            .pop()
            .ok_or_else(|| "pickle stack underflow".to_string())
    };
    let pop_mark = |stack: &mut Vec<Val>| -> Result<Vec<Val>, String> {
        let m = stack
            .iter()
            .rposition(|v| matches!(v, Val::Mark))
            .ok_or("pickle MARK missing")?;
        let items = stack.split_off(m + 1);
        stack.pop();
        Ok(items)
    };
    let line = |i: &mut usize| -> Result<String, String> {
        let end = p[*i..].iter().position(|&c| c == b'\n').ok_or_else(eof)?;
        let s = String::from_utf8_lossy(&p[*i..*i + end]).into_owned();
        *i += end + 1;
        Ok(s)
    };
    loop {
        if copied > COPY_LIMIT {
            return Err("pickle expands beyond the size of a state dict".into());
        }
        if stack.len() > STACK_LIMIT || memo.len() > MEMO_LIMIT {
            return Err(format!(
                "pickle holds more than {STACK_LIMIT} values on its stack or {MEMO_LIMIT} in its memo at byte {i}: not a state dict"
            ));
        }
        let op = *p.get(i).ok_or_else(eof)?;
        i += 1;
        match op {
            0x80 => {
                take(&mut i, 1)?; // PROTO
            }
            0x95 => {
                take(&mut i, 8)?; // FRAME
            }
            b'.' => return pop(&mut stack),         // STOP
            b'(' => stack.push(Val::Mark),          // MARK
            b'N' => stack.push(Val::None),          // NONE
            0x88 | 0x89 => stack.push(Val::Bool),   // NEWTRUE / NEWFALSE
            b')' => stack.push(Val::Tuple(vec![])), // EMPTY_TUPLE
            b']' => stack.push(Val::List(vec![])),  // EMPTY_LIST
            b'}' => stack.push(Val::Dict(vec![])),  // EMPTY_DICT
            b'K' => stack.push(Val::Int(take(&mut i, 1)?[0] as i64)), // BININT1
            b'M' => {
                let s = take(&mut i, 2)?;
                stack.push(Val::Int(u16::from_le_bytes([s[0], s[1]]) as i64))
            }
            b'J' => {
                let s = take(&mut i, 4)?;
                stack.push(Val::Int(i32::from_le_bytes([s[0], s[1], s[2], s[3]]) as i64))
            }
            0x8a => {
                // LONG1
                let n = take(&mut i, 1)?[0] as usize;
                let s = take(&mut i, n)?;
                let mut v: i64 = 0;
                for (k, byte) in s.iter().enumerate().take(8) {
                    v |= (*byte as i64) << (8 * k);
                }
                if n > 0 && n < 8 && s[n - 1] & 0x80 != 0 {
                    v -= 1i64 << (8 * n);
                }
                stack.push(Val::Int(v))
            }
            b'G' => {
                take(&mut i, 8)?;
                stack.push(Val::Float)
            }
            b'X' | 0x8c | b'B' | b'C' | 0x8e => {
                // BINUNICODE, SHORT_BINUNICODE, BINBYTES, SHORT_BINBYTES, BINBYTES8
                let n = match op {
                    0x8c | b'C' => take(&mut i, 1)?[0] as usize,
                    0x8e => {
                        let s = take(&mut i, 8)?;
                        u64::from_le_bytes([s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]])
                            as usize
                    }
                    _ => {
                        let s = take(&mut i, 4)?;
                        u32::from_le_bytes([s[0], s[1], s[2], s[3]]) as usize
                    }
                };
                let s = take(&mut i, n)?;
                stack.push(if op == b'X' || op == 0x8c {
                    Val::Str(String::from_utf8_lossy(s).into_owned())
                } else {
                    Val::Other
                })
            }
            b'c' => {
                // GLOBAL "module\nname\n"
                let m = line(&mut i)?;
                let n = line(&mut i)?;
                stack.push(Val::Global(format!("{m}.{n}")))
            }
            0x93 => {
                // STACK_GLOBAL
                let n = pop(&mut stack)?;
                let m = pop(&mut stack)?;
                match (m, n) {
                    (Val::Str(m), Val::Str(n)) => stack.push(Val::Global(format!("{m}.{n}"))),
                    _ => return Err("STACK_GLOBAL needs two strings".into()),
                }
            }
            b'q' => {
                let k = take(&mut i, 1)?[0] as u64;
                let v = stack.last().ok_or("BINPUT on empty stack")?;
                copied += nodes(v, COPY_LIMIT);
                memo.insert(k, v.clone());
            }
            b'r' => {
                let s = take(&mut i, 4)?;
                let k = u32::from_le_bytes([s[0], s[1], s[2], s[3]]) as u64;
                let v = stack.last().ok_or("LONG_BINPUT on empty stack")?;
                copied += nodes(v, COPY_LIMIT);
                memo.insert(k, v.clone());
            }
            0x94 => {
                // MEMOIZE
                let k = memo.len() as u64;
                let v = stack.last().ok_or("MEMOIZE on empty stack")?;
                copied += nodes(v, COPY_LIMIT);
                memo.insert(k, v.clone());
            }
            b'h' | b'j' => {
                let k = if op == b'h' {
                    take(&mut i, 1)?[0] as u64
                } else {
                    let s = take(&mut i, 4)?;
                    u32::from_le_bytes([s[0], s[1], s[2], s[3]]) as u64
                };
                let v = memo.get(&k).ok_or("pickle memo key missing")?;
                // Memo references are copied: bound the total copied size (memo bombs).
                copied += nodes(v, COPY_LIMIT);
                if copied > COPY_LIMIT {
                    return Err("pickle expands beyond the size of a state dict".into());
                }
                stack.push(v.clone())
            }
            b't' => {
                let items = pop_mark(&mut stack)?;
                shallow(&items, i)?;
                stack.push(Val::Tuple(items))
            }
            0x85..=0x87 => {
                let n = (op - 0x84) as usize;
                let at = stack.len().checked_sub(n).ok_or("pickle stack underflow")?;
                let items = stack.split_off(at);
                shallow(&items, i)?;
                stack.push(Val::Tuple(items))
            }
            b'l' => {
                let items = pop_mark(&mut stack)?;
                shallow(&items, i)?;
                stack.push(Val::List(items))
            }
            b'a' | b'e' => {
                let items = if op == b'a' {
                    vec![pop(&mut stack)?]
                } else {
                    pop_mark(&mut stack)?
                };
                shallow(&items, i)?;
                if let Some(Val::List(l)) = stack.last_mut() {
                    l.extend(items);
                }
            }
            b's' | b'u' => {
                let items = if op == b's' {
                    let v = pop(&mut stack)?;
                    let k = pop(&mut stack)?;
                    vec![k, v]
                } else {
                    pop_mark(&mut stack)?
                };
                shallow(&items, i)?;
                if let Some(Val::Dict(d)) = stack.last_mut() {
                    let mut it = items.into_iter();
                    while let (Some(k), Some(v)) = (it.next(), it.next()) {
                        d.push((k, v));
                    }
                }
            }
            b'Q' => {
                // BINPERSID: ('storage', storage_class, key, location, numel)
                let pid = pop(&mut stack)?;
                let Val::Tuple(f) = pid else {
                    return Err("persistent id is not a tuple".into());
                };
                match (f.get(1), f.get(2)) {
                    (Some(Val::Global(class)), Some(Val::Str(key))) => {
                        stack.push(Val::Storage(storage_dtype(class), key.clone()))
                    }
                    _ => return Err("unrecognised storage persistent id".into()),
                }
            }
            b'R' => {
                let args = pop(&mut stack)?;
                let func = pop(&mut stack)?;
                stack.push(reduce(func, args)?)
            }
            b'b' => {
                pop(&mut stack)?; // BUILD: state of an OrderedDict / Parameter, not needed
            }
            b'0' => {
                pop(&mut stack)?;
            }
            other => return Err(format!("unsupported pickle opcode 0x{other:02x}")),
        }
    }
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
