#!/usr/bin/env python3
"""Writes the seeds of the fuzz targets (fuzz/seeds/<target>/) from the repository's own fixtures.

Run from the repository root: python3 fuzz/make_seeds.py (standard library only). Seeds are
kept small (libFuzzer's default -max_len is taken from the corpus): the real checkpoints keep
their pickles and small storages, their large storages become zeros stored deflated.
"""
import io, json, os, struct, zipfile, glob

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CORPUS = os.path.join(ROOT, "fuzz", "seeds")


def put(target, name, data):
    d = os.path.join(CORPUS, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def safetensors(tensors, metadata=None):
    """tensors: [(name, dtype, shape, bytes)] -> file bytes."""
    header, data = {}, b""
    if metadata is not None:
        header["__metadata__"] = metadata
    for name, dtype, shape, raw in tensors:
        header[name] = {"dtype": dtype, "shape": shape, "data_offsets": [len(data), len(data) + len(raw)]}
        data += raw
    h = json.dumps(header, separators=(",", ":")).encode()
    h += b" " * (-len(h) % 8)
    return struct.pack("<Q", len(h)) + h + data


# --- tokenize: prompt templates, task templates, a few odd strings.
for path in sorted(glob.glob(os.path.join(ROOT, "prompts", "*.txt"))):
    for i, line in enumerate(open(path, encoding="utf-8")):
        line = line.strip()
        if line and not line.startswith("#"):
            put("tokenize", f"{os.path.basename(path)}-{i}", line.encode())
for i, s in enumerate(["pack the gray blocks in the brown box", "&amp; caf\u00e9 \u00e2\u20ac\u2122s",
                       "<|startoftext|>x<|endoftext|>", "a" * 300, "\u3053\u3093\u306b\u3061\u306f 123"]):
    put("tokenize", f"odd-{i}", s.encode())

# --- safetensors: the small parity fixture, the head of the shipped bundle, hand-made files.
put("safetensors", "tokenizer-fixture", open(os.path.join(ROOT, "tests/fixtures/parity/tokenizer.safetensors"), "rb").read())
f32 = struct.pack("<4f", 1, 2, 3, 4)
put("safetensors", "two", safetensors([("a", "F32", [2, 2], f32), ("b", "U8", [3], b"xyz")], {"k": "v"}))
put("safetensors", "dtypes", safetensors([(f"t{d}", d, [2], b"\0" * (2 * n)) for d, n in
                                          [("F16", 2), ("BF16", 2), ("F64", 8), ("I64", 8), ("I32", 4), ("U32", 4), ("BOOL", 1)]]))
put("safetensors", "empty", safetensors([("z", "F32", [0, 3], b"")]))
with open(os.path.join(ROOT, "weights/tabletop-fast/model.safetensors"), "rb") as f:
    put("safetensors", "bundle-head", f.read(4096))

# --- torch_zip: the two Lightning fixtures (torch 2 layout and torch 1 `archive/`).
for name in ["sample-lightning.ckpt", "sample-lightning-v1.ckpt"]:
    src = zipfile.ZipFile(os.path.join(ROOT, "tests/fixtures/parity/ckpt", name))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        for info in src.infolist():
            data = src.read(info)
            if len(data) > 256:
                z.writestr(info.filename, b"\0" * len(data), compress_type=zipfile.ZIP_DEFLATED)
            else:
                z.writestr(info.filename, data, compress_type=zipfile.ZIP_STORED)
    put("torch_zip", name, out.getvalue())
    # Its pickle alone, stored as the only entry.
    pkl = [n for n in src.namelist() if n.endswith("data.pkl")][0]
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        z.writestr(pkl, src.read(pkl))
    put("torch_zip", name + ".pkl-only", out.getvalue())

# --- episode_file: episode-shaped files with a short grid (the reader refuses their shapes
# late, after metadata and every other check), and one of 0 steps with the real grid.
def episode(steps, h, w):
    t = steps
    tensors = [("color", "U8", [t + 1, h, w, 3], b"\0" * ((t + 1) * h * w * 3)),
               ("height", "F32", [t + 1, h, w], b"\0" * ((t + 1) * h * w * 4)),
               ("pick_pose", "F64", [t, 7], b"\0" * (t * 56)), ("place_pose", "F64", [t, 7], b"\0" * (t * 56)),
               ("pick_px", "I64", [t, 2], b"\0" * (t * 16)), ("place_px", "I64", [t, 2], b"\0" * (t * 16)),
               ("rot_index", "I64", [t], b"\0" * (t * 8)), ("confidence", "F32", [t, 2], b"\0" * (t * 8)),
               ("reward", "F64", [t], b"\0" * (t * 8))]
    meta = {"format": "cliport-episode/1", "task": "packing-shapes", "seed": "10001", "split": "test",
            "instructions": json.dumps(["pack the heart in the brown box"] * t), "total_reward": "1", "steps": str(t)}
    return safetensors(tensors, meta)
put("episode_file", "small-grid-1", episode(1, 4, 2))
put("episode_file", "small-grid-0", episode(0, 2, 2))
put("episode_file", "no-meta", safetensors([("color", "U8", [1], b"\0")]))

# --- prompts: the shipped prompt files.
for path in sorted(glob.glob(os.path.join(ROOT, "prompts", "*.txt"))):
    put("prompts", os.path.basename(path), open(path, "rb").read())

# --- task_toml: the shipped variant files.
for path in sorted(glob.glob(os.path.join(ROOT, "tasks", "*.toml"))):
    if not path.endswith("palette.toml"):
        put("task_toml", os.path.basename(path), open(path, "rb").read())
