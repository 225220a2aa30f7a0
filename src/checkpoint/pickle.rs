//! The subset of Python's pickle that `torch.save` writes for a state dict, read with bounds.
//!
//! It replaces `candle_core::pickle` for files from elsewhere: that reader allocates whatever a
//! length field claims, clones memo entries without limit (a few bytes can ask for exponential
//! memory), recurses without limit when it drops or prints nested objects, and panics on some
//! malformed argument lists. Here every such quantity has a rule ([`RULE_SIZE`],
//! [`RULE_DEPTH`], [`RULE_MEMO`], [`RULE_OBJECTS`]) and breaking it is an error, never a panic
//! or an allocation beyond the pickle's own size.
//!
//! The semantics follow candle's reader (so the same checkpoints give the same tensors, in the
//! same order), plus the protocol-4 opcodes `SHORT_BINUNICODE`, `MEMOIZE` and `FRAME`.

use candle_core::DType;

/// Nesting of containers (tuples, lists, dicts, reduce/build arguments).
pub const MAX_DEPTH: u32 = 256;
/// Memo slots (indices of `BINPUT`/`LONG_BINPUT`/`MEMOIZE`).
pub const MAX_MEMO: u32 = 1 << 20;
/// Objects created, copies from the memo included.
pub const MAX_OBJECTS: u64 = 1 << 24;

pub const RULE_SIZE: &str = "declared lengths fit in the pickle";
pub const RULE_DEPTH: &str = "pickle nesting is at most 256 deep";
pub const RULE_MEMO: &str = "memo indices are below 2^20 and refer to stored objects";
pub const RULE_OBJECTS: &str = "the pickle builds at most 2^24 objects";
pub const RULE_SYNTAX: &str = "the pickle uses only the opcodes of torch.save, correctly";

/// A broken rule: which, and what broke it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PickleError {
    pub rule: &'static str,
    pub detail: String,
}

fn err<T>(rule: &'static str, detail: impl Into<String>) -> Result<T, PickleError> {
    Err(PickleError {
        rule,
        detail: detail.into(),
    })
}

#[derive(Debug, Clone, PartialEq)]
enum Obj {
    Class(String, String),
    Int(i64),
    Float(f64),
    Str(String),
    Bool(bool),
    None,
    Mark,
    Tuple(Vec<Node>),
    List(Vec<Node>),
    Dict(Vec<(Node, Node)>),
    Reduce(Box<Node>, Box<Node>),
    Build(Box<Node>, Box<Node>),
    PersistentLoad(Box<Node>),
}

/// An object with the size (objects in it) and depth of its tree.
#[derive(Debug, Clone, PartialEq)]
struct Node {
    obj: Obj,
    size: u64,
    depth: u32,
}

impl Node {
    fn leaf(obj: Obj) -> Self {
        Node {
            obj,
            size: 1,
            depth: 0,
        }
    }
}

/// The pickle machine: stack, memo and the running object count.
struct Machine<'a> {
    data: &'a [u8],
    at: usize,
    stack: Vec<Node>,
    memo: std::collections::HashMap<u32, Node>,
    objects: u64,
}

impl<'a> Machine<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], PickleError> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.data.len());
        let Some(end) = end else {
            return err(
                RULE_SIZE,
                format!(
                    "{n} bytes wanted at byte {} of a {}-byte pickle",
                    self.at,
                    self.data.len()
                ),
            );
        };
        let s = &self.data[self.at..end];
        self.at = end;
        Ok(s)
    }

    fn u8(&mut self) -> Result<u8, PickleError> {
        Ok(self.take(1)?[0])
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], PickleError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }

    fn line(&mut self) -> Result<String, PickleError> {
        let rest = &self.data[self.at..];
        let Some(n) = rest.iter().position(|&b| b == b'\n') else {
            return err(RULE_SIZE, "a GLOBAL name has no end of line");
        };
        let s = String::from_utf8_lossy(&rest[..n])
            .trim_end_matches('\r')
            .to_string();
        self.at += n + 1;
        Ok(s)
    }

    fn count(&mut self, n: u64) -> Result<(), PickleError> {
        self.objects = self.objects.saturating_add(n);
        if self.objects > MAX_OBJECTS {
            return err(
                RULE_OBJECTS,
                format!("{} objects by byte {}", self.objects, self.at),
            );
        }
        Ok(())
    }

    fn push(&mut self, node: Node) -> Result<(), PickleError> {
        if node.depth > MAX_DEPTH {
            return err(
                RULE_DEPTH,
                format!("an object {} deep at byte {}", node.depth, self.at),
            );
        }
        self.stack.push(node);
        Ok(())
    }

    fn push_leaf(&mut self, obj: Obj) -> Result<(), PickleError> {
        self.count(1)?;
        self.push(Node::leaf(obj))
    }

    /// A container of `children`, counted.
    fn container(&mut self, children: &[&Node], obj: Obj) -> Result<Node, PickleError> {
        self.count(1)?;
        let size = children.iter().fold(1u64, |s, c| s.saturating_add(c.size));
        let depth = children.iter().map(|c| c.depth + 1).max().unwrap_or(1);
        Ok(Node { obj, size, depth })
    }

    fn pop(&mut self) -> Result<Node, PickleError> {
        match self.stack.pop() {
            Some(n) if n.obj != Obj::Mark => Ok(n),
            Some(_) => err(
                RULE_SYNTAX,
                format!("a MARK used as a value at byte {}", self.at),
            ),
            None => err(
                RULE_SYNTAX,
                format!("the stack is empty at byte {}", self.at),
            ),
        }
    }

    fn pop_to_mark(&mut self) -> Result<Vec<Node>, PickleError> {
        let Some(i) = self.stack.iter().rposition(|n| n.obj == Obj::Mark) else {
            return err(RULE_SYNTAX, format!("no MARK before byte {}", self.at));
        };
        let items = self.stack.split_off(i + 1);
        self.stack.pop();
        Ok(items)
    }

    /// Adds `children` to the container on top of the stack (list for `APPEND(S)`, dict for
    /// `SETITEM(S)`, `pairs` telling which).
    fn extend_top(&mut self, children: Vec<Node>, pairs: bool) -> Result<(), PickleError> {
        let at = self.at;
        let Some(top) = self.stack.last_mut() else {
            return err(RULE_SYNTAX, format!("the stack is empty at byte {at}"));
        };
        let size = children.iter().fold(0u64, |s, c| s.saturating_add(c.size));
        let depth = children.iter().map(|c| c.depth + 1).max().unwrap_or(0);
        match (&mut top.obj, pairs) {
            (Obj::List(items), false) => items.extend(children),
            (Obj::Dict(items), true) => {
                if !children.len().is_multiple_of(2) {
                    return err(
                        RULE_SYNTAX,
                        format!("an odd number of dict items at byte {at}"),
                    );
                }
                // As candle: a SETITEMS batch is stored last pair first.
                let mut children = children;
                while let (Some(v), Some(k)) = (children.pop(), children.pop()) {
                    items.push((k, v));
                }
            }
            _ => {
                return err(
                    RULE_SYNTAX,
                    format!("items added to something that is not a list or dict at byte {at}"),
                )
            }
        }
        top.size = top.size.saturating_add(size);
        top.depth = top.depth.max(depth);
        if top.depth > MAX_DEPTH {
            return err(
                RULE_DEPTH,
                format!("an object {} deep at byte {at}", top.depth),
            );
        }
        Ok(())
    }

    fn memo_put(&mut self, id: u32) -> Result<(), PickleError> {
        if id >= MAX_MEMO {
            return err(RULE_MEMO, format!("memo index {id}"));
        }
        let Some(top) = self.stack.last() else {
            return err(
                RULE_SYNTAX,
                format!("the stack is empty at byte {}", self.at),
            );
        };
        let top = top.clone();
        self.count(top.size)?;
        self.memo.insert(id, top);
        Ok(())
    }

    fn memo_get(&mut self, id: u32) -> Result<(), PickleError> {
        let Some(node) = self.memo.get(&id) else {
            return err(RULE_MEMO, format!("memo index {id} was never stored"));
        };
        let node = node.clone();
        self.count(node.size)?;
        self.push(node)
    }

    /// Runs one opcode; `true` at `STOP`.
    fn step(&mut self) -> Result<bool, PickleError> {
        let op = self.u8()?;
        match op {
            0x80 => {
                self.u8()?;
            }
            0x95 => {
                self.array::<8>()?;
            }
            b'c' => {
                let (module, name) = (self.line()?, self.line()?);
                self.push_leaf(Obj::Class(module, name))?;
            }
            b'K' => {
                let v = self.u8()? as i64;
                self.push_leaf(Obj::Int(v))?;
            }
            b'M' => {
                let v = u16::from_le_bytes(self.array()?) as i64;
                self.push_leaf(Obj::Int(v))?;
            }
            b'J' => {
                let v = i32::from_le_bytes(self.array()?) as i64;
                self.push_leaf(Obj::Int(v))?;
            }
            0x8a => {
                let n = self.u8()? as usize;
                if n > 8 {
                    return err(RULE_SIZE, format!("a LONG1 of {n} bytes (at most 8)"));
                }
                let b = self.take(n)?;
                let mut v: i64 = 0;
                for (i, &x) in b.iter().enumerate() {
                    v |= (x as i64) << (8 * i);
                }
                if (1..8).contains(&n) && b[n - 1] & 0x80 != 0 {
                    v -= 1i64 << (8 * n);
                }
                self.push_leaf(Obj::Int(v))?;
            }
            b'G' => {
                let v = f64::from_be_bytes(self.array()?);
                self.push_leaf(Obj::Float(v))?;
            }
            b'X' | 0x8c => {
                let n = if op == b'X' {
                    u32::from_le_bytes(self.array()?) as usize
                } else {
                    self.u8()? as usize
                };
                let b = self.take(n)?;
                let Ok(s) = std::str::from_utf8(b) else {
                    return err(
                        RULE_SYNTAX,
                        format!("a string that is not UTF-8 before byte {}", self.at),
                    );
                };
                self.push_leaf(Obj::Str(s.to_string()))?;
            }
            0x88 => self.push_leaf(Obj::Bool(true))?,
            0x89 => self.push_leaf(Obj::Bool(false))?,
            b'N' => self.push_leaf(Obj::None)?,
            b'(' => self.push_leaf(Obj::Mark)?,
            b')' => self.push_leaf(Obj::Tuple(Vec::new()))?,
            b']' => self.push_leaf(Obj::List(Vec::new()))?,
            b'}' => self.push_leaf(Obj::Dict(Vec::new()))?,
            b't' => {
                let items = self.pop_to_mark()?;
                let n = self.container(&items.iter().collect::<Vec<_>>(), Obj::None)?;
                self.push(Node {
                    obj: Obj::Tuple(items),
                    ..n
                })?;
            }
            0x85..=0x87 => {
                let k = (op - 0x84) as usize;
                let mut items = Vec::with_capacity(k);
                for _ in 0..k {
                    items.push(self.pop()?);
                }
                items.reverse();
                let n = self.container(&items.iter().collect::<Vec<_>>(), Obj::None)?;
                self.push(Node {
                    obj: Obj::Tuple(items),
                    ..n
                })?;
            }
            b'd' => {
                let items = self.pop_to_mark()?;
                let d = self.container(&[], Obj::Dict(Vec::new()))?;
                self.push(d)?;
                self.extend_top(items, true)?;
            }
            b'a' => {
                let v = self.pop()?;
                self.extend_top(vec![v], false)?;
            }
            b'e' => {
                let items = self.pop_to_mark()?;
                self.extend_top(items, false)?;
            }
            b's' => {
                let v = self.pop()?;
                let k = self.pop()?;
                self.extend_top(vec![k, v], true)?;
            }
            b'u' => {
                let items = self.pop_to_mark()?;
                self.extend_top(items, true)?;
            }
            b'Q' => {
                let id = self.pop()?;
                let n = self.container(&[&id], Obj::None)?;
                self.push(Node {
                    obj: Obj::PersistentLoad(Box::new(id)),
                    ..n
                })?;
            }
            b'R' | 0x81 => {
                let args = self.pop()?;
                let callable = self.pop()?;
                let ordered = matches!(&callable.obj, Obj::Class(m, c)
                    if op == b'R' && m == "collections" && (c == "OrderedDict" || c == "defaultdict"));
                if ordered {
                    self.push_leaf(Obj::Dict(Vec::new()))?;
                } else {
                    let n = self.container(&[&callable, &args], Obj::None)?;
                    self.push(Node {
                        obj: Obj::Reduce(Box::new(callable), Box::new(args)),
                        ..n
                    })?;
                }
            }
            b'b' => {
                let args = self.pop()?;
                let obj = self.pop()?;
                match (obj, args) {
                    (
                        Node {
                            obj: Obj::Dict(mut d),
                            size,
                            depth,
                        },
                        Node {
                            obj: Obj::Dict(items),
                            size: s2,
                            depth: d2,
                        },
                    ) => {
                        d.extend(items);
                        let (size, depth) = (size.saturating_add(s2), depth.max(d2));
                        self.push(Node {
                            obj: Obj::Dict(d),
                            size,
                            depth,
                        })?;
                    }
                    (obj, args) => {
                        let n = self.container(&[&obj, &args], Obj::None)?;
                        self.push(Node {
                            obj: Obj::Build(Box::new(obj), Box::new(args)),
                            ..n
                        })?;
                    }
                }
            }
            b'h' => {
                let id = self.u8()? as u32;
                self.memo_get(id)?;
            }
            b'j' => {
                let id = u32::from_le_bytes(self.array()?);
                self.memo_get(id)?;
            }
            b'q' => {
                let id = self.u8()? as u32;
                self.memo_put(id)?;
            }
            b'r' => {
                let id = u32::from_le_bytes(self.array()?);
                self.memo_put(id)?;
            }
            0x94 => {
                let id = u32::try_from(self.memo.len()).unwrap_or(u32::MAX);
                self.memo_put(id)?;
            }
            b'.' => return Ok(true),
            other => {
                return err(
                    RULE_SYNTAX,
                    format!("opcode 0x{other:02x} at byte {}", self.at - 1),
                )
            }
        }
        Ok(false)
    }
}

/// Runs a pickle to its `STOP` and returns the object on top of the stack.
fn unpickle(data: &[u8]) -> Result<Node, PickleError> {
    let mut m = Machine {
        data,
        at: 0,
        stack: Vec::new(),
        memo: Default::default(),
        objects: 0,
    };
    while !m.step()? {}
    m.pop()
}

/// A tensor as the pickle describes it: where its storage is and how the view cuts it.
#[derive(Debug, Clone, PartialEq)]
pub struct PickledTensor {
    pub name: String,
    pub dtype: DType,
    pub dims: Vec<usize>,
    pub strides: Vec<usize>,
    /// Offset of the first element, in elements.
    pub offset: usize,
    /// The storage's zip entry (`<dir>/<key>`).
    pub path: String,
    /// Elements in the storage.
    pub storage_size: usize,
}

/// The tensors of the state dict in `data` (a `data.pkl` whose storages live under `dir`): the
/// dict under `key` when given, else the top-level dict. Entries that are not tensors, or are
/// tensors of a storage type without a candle dtype, are left out (as candle does).
pub fn pickled_tensors(
    data: &[u8],
    dir: &str,
    key: Option<&str>,
) -> Result<Vec<PickledTensor>, PickleError> {
    let mut obj = unpickle(data)?.obj;
    // A TorchScript-style module wraps the dict: BUILD(REDUCE(__torch__.Module, …), dict).
    if let Obj::Build(callable, args) = &obj {
        if let Obj::Reduce(c, _) = &callable.obj {
            if matches!(&c.obj, Obj::Class(m, n) if m == "__torch__" && n == "Module") {
                obj = args.obj.clone();
            }
        }
    }
    if let (Some(key), Obj::Dict(items)) = (key, &obj) {
        let found = items
            .iter()
            .find(|(k, _)| matches!(&k.obj, Obj::Str(s) if s == key));
        match found {
            Some((_, v)) => obj = v.obj.clone(),
            None => return err(RULE_SYNTAX, format!("no entry {key:?}")),
        }
    }
    let Obj::Dict(items) = obj else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    for (k, v) in items {
        let Obj::Str(name) = k.obj else { continue };
        if let Some(t) = tensor_of(&name, v.obj, dir)? {
            out.push(t);
        }
    }
    Ok(out)
}

fn class_is(o: &Obj, module: &str, name: &str) -> bool {
    matches!(o, Obj::Class(m, n) if m == module && n == name)
}

fn bad_tensor<T>(name: &str, what: &str) -> Result<T, PickleError> {
    err(RULE_SYNTAX, format!("tensor {name:?}: {what}"))
}

/// The tensor a state-dict value rebuilds, if it is one.
fn tensor_of(name: &str, value: Obj, dir: &str) -> Result<Option<PickledTensor>, PickleError> {
    let Obj::Reduce(callable, args) = value else {
        return Ok(None);
    };
    let (callable, args) = if class_is(&callable.obj, "torch._tensor", "_rebuild_from_type_v2") {
        match args.obj {
            Obj::Tuple(mut a) if a.len() >= 3 => {
                let inner = a.swap_remove(2);
                (a.swap_remove(0).obj, inner.obj)
            }
            _ => return bad_tensor(name, "_rebuild_from_type_v2 needs (func, type, args, …)"),
        }
    } else if class_is(&callable.obj, "torch._utils", "_rebuild_parameter") {
        match args.obj {
            Obj::Tuple(mut a) if !a.is_empty() => match a.swap_remove(0).obj {
                Obj::Reduce(c, a) => (c.obj, a.obj),
                _ => return bad_tensor(name, "_rebuild_parameter of something not rebuilt"),
            },
            _ => return bad_tensor(name, "_rebuild_parameter needs (data, …)"),
        }
    } else {
        (callable.obj, args.obj)
    };
    if !class_is(&callable, "torch._utils", "_rebuild_tensor_v2") {
        return Ok(None);
    }
    let Obj::Tuple(a) = args else {
        return bad_tensor(name, "_rebuild_tensor_v2 arguments are not a tuple");
    };
    let [storage, offset, size, stride, ..] = a.as_slice() else {
        return bad_tensor(
            name,
            "_rebuild_tensor_v2 needs (storage, offset, size, stride, …)",
        );
    };
    let Obj::PersistentLoad(storage) = &storage.obj else {
        return bad_tensor(name, "the storage is not a persistent id");
    };
    let Obj::Tuple(s) = &storage.obj else {
        return bad_tensor(name, "the storage id is not a tuple");
    };
    let [_, class, key, _, count, ..] = s.as_slice() else {
        return bad_tensor(
            name,
            "the storage id needs (kind, class, key, location, size)",
        );
    };
    let (Obj::Class(_, class), Obj::Str(key), Obj::Int(count), Obj::Int(offset)) =
        (&class.obj, &key.obj, &count.obj, &offset.obj)
    else {
        return bad_tensor(
            name,
            "the storage class, key, size or offset has the wrong type",
        );
    };
    let dtype = match class.as_str() {
        "FloatStorage" => DType::F32,
        "DoubleStorage" => DType::F64,
        "HalfStorage" => DType::F16,
        "BFloat16Storage" => DType::BF16,
        "ByteStorage" => DType::U8,
        "LongStorage" => DType::I64,
        _ => return Ok(None),
    };
    let ints = |o: &Node, what: &str| -> Result<Vec<usize>, PickleError> {
        let Obj::Tuple(items) = &o.obj else {
            return bad_tensor(name, &format!("{what} is not a tuple"));
        };
        items
            .iter()
            .map(|i| match i.obj {
                Obj::Int(v) => usize::try_from(v).ok(),
                _ => None,
            })
            .collect::<Option<Vec<_>>>()
            .map_or_else(
                || bad_tensor(name, &format!("{what} holds a negative or non-integer")),
                Ok,
            )
    };
    let (dims, strides) = (ints(size, "size")?, ints(stride, "stride")?);
    if dims.len() != strides.len() {
        return bad_tensor(name, "size and stride differ in length");
    }
    let (Ok(offset), Ok(storage_size)) = (usize::try_from(*offset), usize::try_from(*count)) else {
        return bad_tensor(name, "a negative offset or storage size");
    };
    Ok(Some(PickledTensor {
        name: name.to_string(),
        dtype,
        dims,
        strides,
        offset,
        path: format!("{dir}/{key}"),
        storage_size,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rule(data: &[u8]) -> &'static str {
        unpickle(data).map(|_| ()).unwrap_err().rule
    }

    #[test]
    fn limits_are_rules_not_crashes() {
        // A string claiming 4 GiB in a 6-byte pickle.
        assert_eq!(rule(b"X\xff\xff\xff\xff."), RULE_SIZE);
        // Nesting 300 empty lists deep: ] ( … a a a.
        let mut deep = vec![b']'; 300];
        deep.extend(std::iter::repeat_n(b'a', 299));
        deep.push(b'.');
        assert_eq!(rule(&deep), RULE_DEPTH);
        // Doubling through the memo: each round puts a tuple of two copies of the last.
        let mut laughs = b"K\x01q\x00".to_vec();
        for _ in 0..40 {
            laughs.extend_from_slice(b"h\x00h\x00\x86q\x00");
        }
        laughs.push(b'.');
        assert_eq!(rule(&laughs), RULE_OBJECTS);
        assert_eq!(rule(b"K\x01r\xff\xff\xff\x7f."), RULE_MEMO);
        assert_eq!(rule(b"h\x05."), RULE_MEMO);
        assert_eq!(rule(b"\x8a\x09123456789."), RULE_SIZE);
        assert_eq!(rule(b"a."), RULE_SYNTAX);
        assert_eq!(rule(b"K"), RULE_SIZE);
        assert_eq!(rule(b"\xfe"), RULE_SYNTAX);
    }

    #[test]
    fn long1_is_signed() {
        let n = unpickle(b"\x8a\x01\xff.").unwrap();
        assert_eq!(n.obj, Obj::Int(-1));
        let n = unpickle(b"\x8a\x02\xff\x00.").unwrap();
        assert_eq!(n.obj, Obj::Int(255));
    }
}
