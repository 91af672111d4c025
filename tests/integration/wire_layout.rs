//! The wire types' layouts in every definition other languages use — the
//! byte tables of `docs/ipc.md`, the C header `ipc/include/vdpg_ipc.h` and
//! the Python ctypes module `examples/python/vdpg_wire.py` — equal the Rust
//! types of `vdpg_ipc::wire` (sizes, alignments, offsets and sizes of every
//! field, type names, constants). The header is also compiled, so its
//! static asserts hold for a real C compiler. Without `cc` or `python3` the
//! part that needs them is skipped; under `CI=true` it fails instead.

use crate::harness::proc::text;
use std::collections::BTreeMap;
use std::mem::{align_of, offset_of, size_of, size_of_val};
use std::path::PathBuf;
use std::process::Command;
use vdpg_ipc::wire::*;

/// One struct: name, size, alignment and its fields (name, offset, size).
#[derive(Debug, Clone, PartialEq)]
struct Layout {
    name: String,
    size: usize,
    align: usize,
    fields: Vec<(String, usize, usize)>,
}

/// The layout of a wire type, from the compiler. The destructuring makes
/// the field list exhaustive: a field added to or removed from the Rust
/// type fails to compile here.
macro_rules! layout {
    ($t:ident { $($f:ident),* $(,)? }) => {{
        let v = $t::default();
        let $t { $($f: _),* } = v;
        Layout {
            name: stringify!($t).to_owned(),
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: vec![$((stringify!($f).to_owned(), offset_of!($t, $f), size_of_val(&v.$f))),*],
        }
    }};
}

/// Every wire type, in the order of `docs/ipc.md`.
fn rust_layouts() -> Vec<Layout> {
    vec![
        layout!(Cell {
            density,
            orientation
        }),
        layout!(FieldBlockHeader {
            protocol_version,
            flags,
            field_id,
            generation,
            grid_dims,
            block_index,
            element_size,
            origin,
            block_origin,
            block_dims,
            block_count,
            reserved,
        }),
        layout!(Point { x, y, z }),
        layout!(SegmentHeader {
            protocol_version,
            op,
            sequence,
            plan_generation,
            field_id,
            field_generation,
            path_id,
            layer,
            layer_height_nm,
            daemon_id,
        }),
        layout!(Heartbeat {
            protocol_version,
            reserved,
            daemon_id,
            last_sequence,
            plan_generation,
            beat,
        }),
        layout!(ControlMessage {
            protocol_version,
            kind,
            nonce
        }),
        layout!(StatusMessage {
            protocol_version,
            kind,
            nonce,
            accepted_field_id,
            accepted_generation,
            rejected_field_id,
            rejected_generation,
            plan_generation,
            path_count,
            plan_micros,
            blocks_received,
            rejected_count,
            last_sequence,
            message_len,
            reserved,
            message,
            coalesced_count,
            abandoned_count,
            oversize_count,
        }),
    ]
}

/// The protocol constants other definitions must repeat.
fn rust_constants() -> BTreeMap<&'static str, u64> {
    BTreeMap::from([
        ("PROTOCOL_VERSION", u64::from(PROTOCOL_VERSION)),
        ("FLAG_END_OF_GENERATION", u64::from(FLAG_END_OF_GENERATION)),
        ("FLAG_FINAL", u64::from(FLAG_FINAL)),
        ("FLAGS_KNOWN", u64::from(FLAGS_KNOWN)),
        ("OP_PATH_ADDED", u64::from(OP_PATH_ADDED)),
        ("OP_PATH_REMOVED", u64::from(OP_PATH_REMOVED)),
        ("OP_GENERATION_COMPLETE", u64::from(OP_GENERATION_COMPLETE)),
        ("OP_RESET", u64::from(OP_RESET)),
        ("CONTROL_HELLO", u64::from(CONTROL_HELLO)),
        ("CONTROL_RESYNC", u64::from(CONTROL_RESYNC)),
        ("STATUS_READY", u64::from(STATUS_READY)),
        ("STATUS_ACCEPTED", u64::from(STATUS_ACCEPTED)),
        ("STATUS_PLANNED", u64::from(STATUS_PLANNED)),
        ("STATUS_REJECTED", u64::from(STATUS_REJECTED)),
        ("STATUS_SHUTDOWN", u64::from(STATUS_SHUTDOWN)),
        ("STATUS_ABANDONED", u64::from(STATUS_ABANDONED)),
        ("STATUS_MESSAGE_BYTES", STATUS_MESSAGE_BYTES as u64),
    ])
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(root().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

fn under_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true")
}

/// `Some(program)` when it runs; `None` (skip) when it does not, except
/// under `CI=true`, where that fails the test.
fn tool(program: &str, version_arg: &str) -> Option<String> {
    let ok = Command::new(program)
        .arg(version_arg)
        .output()
        .is_ok_and(|o| o.status.success());
    match (ok, under_ci()) {
        (true, _) => Some(program.to_owned()),
        (false, true) => panic!("CI=true but {program} does not run"),
        (false, false) => {
            eprintln!("{program} not found: skipped");
            None
        }
    }
}

/// Every Rust struct has no padding: its fields tile it exactly, in order.
/// (So a field the `layout!` list missed would also show here.)
#[test]
fn the_rust_wire_types_have_no_padding() {
    for l in rust_layouts() {
        let mut at = 0;
        for (name, offset, size) in &l.fields {
            assert_eq!(
                *offset, at,
                "{}.{name} is not where the previous ended",
                l.name
            );
            at += size;
        }
        assert_eq!(at, l.size, "{} has trailing padding", l.name);
    }
}

/// The iceoryx2 type names in `ipc/src/wire.rs`, by struct name (the
/// `#[type_name("…")]` attribute before each `pub struct`).
fn rust_type_names() -> BTreeMap<String, String> {
    let src = read("ipc/src/wire.rs");
    let mut out = BTreeMap::new();
    let mut pending: Option<String> = None;
    for line in src.lines().map(str::trim) {
        if let Some(rest) = line.strip_prefix("#[type_name(\"") {
            pending = rest.split('"').next().map(str::to_owned);
        } else if let Some(rest) = line.strip_prefix("pub struct ") {
            let name: String = rest
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            if let Some(t) = pending.take() {
                out.insert(name, t);
            }
        }
    }
    out
}

/// `docs/ipc.md`'s byte tables (`### \`Name\` — N bytes, align A` and the
/// `| offset | size | type | field |` rows below it) say what Rust does.
#[test]
fn docs_ipc_md_tables_equal_the_rust_layouts() {
    let doc = read("docs/ipc.md");
    let mut found: Vec<Layout> = Vec::new();
    // Rows belong to the last layout heading until the next heading.
    let mut open = false;
    for line in doc.lines() {
        if line.starts_with('#') {
            open = false;
        }
        if let Some(rest) = line.strip_prefix("### `") {
            let mut parts = rest.splitn(2, '`');
            let name = parts.next().unwrap_or_default().to_owned();
            let tail = parts.next().unwrap_or_default();
            // "— 104 bytes, align 8"
            let nums: Vec<usize> = tail
                .split(|c: char| !c.is_ascii_digit())
                .filter_map(|s| s.parse().ok())
                .collect();
            if let [size, align] = nums[..] {
                found.push(Layout {
                    name,
                    size,
                    align,
                    fields: Vec::new(),
                });
                open = true;
            }
        } else if let Some(l) = found.last_mut().filter(|_| open) {
            let cells: Vec<&str> = line.split('|').map(str::trim).collect();
            if cells.len() >= 5 {
                if let (Ok(off), Ok(size)) = (cells[1].parse(), cells[2].parse()) {
                    let field = cells[4]
                        .split('`')
                        .nth(1)
                        .unwrap_or_else(|| panic!("no `field` in {line:?}"));
                    l.fields.push((field.to_owned(), off, size));
                }
            }
        }
    }
    assert_eq!(
        found,
        rust_layouts(),
        "docs/ipc.md differs from the Rust types"
    );
}

/// The C header's `VDPG_ASSERT_*` lines, type names and constants equal
/// the Rust ones, and the header compiles as C11 (so the compiler agrees
/// with every number in it).
#[test]
fn the_c_header_equals_the_rust_layouts_and_compiles() {
    let h = read("ipc/include/vdpg_ipc.h");
    let args = |line: &str, macro_name: &str| -> Option<Vec<String>> {
        let rest = line.trim().strip_prefix(macro_name)?.strip_prefix('(')?;
        let inner = rest.strip_suffix(");")?;
        Some(inner.split(',').map(|s| s.trim().to_owned()).collect())
    };
    let mut found: Vec<Layout> = Vec::new();
    let mut names = BTreeMap::new();
    let mut constants = BTreeMap::new();
    for line in h.lines() {
        if let Some(a) = args(line, "VDPG_ASSERT_SIZE") {
            found.push(Layout {
                name: a[0].strip_prefix("vdpg_").expect("vdpg_ prefix").to_owned(),
                size: a[1].parse().unwrap(),
                align: a[2].parse().unwrap(),
                fields: Vec::new(),
            });
        } else if let Some(a) = args(line, "VDPG_ASSERT_FIELD") {
            let l = found.last_mut().expect("a field before its struct");
            assert_eq!(format!("vdpg_{}", l.name), a[0], "{line}");
            l.fields
                .push((a[1].clone(), a[2].parse().unwrap(), a[3].parse().unwrap()));
        } else if let Some(rest) = line.strip_prefix("#define VDPG_TYPE_NAME_") {
            let (name, value) = rest.split_once(' ').expect("name and value");
            names.insert(name.to_owned(), value.trim().trim_matches('"').to_owned());
        } else if let Some(rest) = line.strip_prefix("#define VDPG_") {
            if let Some((name, value)) = rest.split_once(' ') {
                if let Ok(v) = value.trim().trim_end_matches('u').parse::<u64>() {
                    constants.insert(name.to_owned(), v);
                }
            }
        }
    }
    assert_eq!(
        found,
        rust_layouts(),
        "vdpg_ipc.h differs from the Rust types"
    );
    assert_eq!(names, rust_type_names(), "type names in vdpg_ipc.h");
    let want: BTreeMap<String, u64> = rust_constants()
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect();
    assert_eq!(constants, want, "constants in vdpg_ipc.h");

    let Some(cc) = tool("cc", "--version") else {
        return;
    };
    let dir = scratch!();
    let src = dir.join("check.c");
    std::fs::write(
        &src,
        "#include \"vdpg_ipc.h\"\nint main(void) { return (int)sizeof(vdpg_StatusMessage) - 368; }\n",
    )
    .unwrap();
    let out = Command::new(cc)
        .args(["-std=c11", "-Wall", "-Wextra", "-pedantic", "-Werror", "-I"])
        .arg(root().join("ipc/include"))
        .arg(&src)
        .arg("-o")
        .arg(dir.join("check"))
        .output()
        .expect("run cc");
    assert!(out.status.success(), "{}", text(&out));
    let run = Command::new(dir.join("check")).output().expect("run check");
    assert!(run.status.success(), "{}", text(&run));
}

/// `vdpg_wire.py --layout` (ctypes' own sizes and offsets) equals the Rust
/// types, type names, constants and service settings.
#[test]
fn the_python_ctypes_module_equals_the_rust_layouts() {
    let Some(python) = tool("python3", "--version") else {
        return;
    };
    let script = root().join("examples/python/vdpg_wire.py");
    let out = Command::new(python)
        .arg(&script)
        .arg("--layout")
        .output()
        .expect("run python3");
    assert!(out.status.success(), "{}", text(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("layout JSON");
    let num = |v: &serde_json::Value| v.as_u64().unwrap_or_else(|| panic!("{v} is no number"));
    let mut found = Vec::new();
    let mut names = BTreeMap::new();
    for t in v["types"].as_array().expect("types") {
        let name = t["struct"].as_str().unwrap().to_owned();
        names.insert(name.clone(), t["type_name"].as_str().unwrap().to_owned());
        found.push(Layout {
            name,
            size: num(&t["size"]) as usize,
            align: num(&t["align"]) as usize,
            fields: t["fields"]
                .as_array()
                .unwrap()
                .iter()
                .map(|f| {
                    (
                        f["name"].as_str().unwrap().to_owned(),
                        num(&f["offset"]) as usize,
                        num(&f["size"]) as usize,
                    )
                })
                .collect(),
        });
    }
    assert_eq!(
        found,
        rust_layouts(),
        "vdpg_wire.py differs from the Rust types"
    );
    assert_eq!(names, rust_type_names(), "type names in vdpg_wire.py");

    use vdpg_ipc::transport as t;
    let mut want: BTreeMap<String, serde_json::Value> = rust_constants()
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v.into()))
        .collect();
    for (k, v) in [
        ("MAX_ELEMENTS", vdpg_ipc::validate::MAX_ELEMENTS),
        ("MAX_SUBSCRIBERS", t::MAX_SUBSCRIBERS as u64),
        ("MAX_PUBLISHERS", t::MAX_PUBLISHERS as u64),
        ("MAX_NODES", t::MAX_NODES as u64),
        ("BLOCK_BUFFER", t::BLOCK_BUFFER as u64),
        ("SEGMENT_BUFFER", t::SEGMENT_BUFFER as u64),
        ("SMALL_BUFFER", t::SMALL_BUFFER as u64),
        ("MAX_PREFIX_LEN", t::MAX_PREFIX_LEN as u64),
    ] {
        want.insert(k.to_owned(), v.into());
    }
    want.insert(
        "BACKPRESSURE_TIMEOUT".to_owned(),
        t::BACKPRESSURE_TIMEOUT.as_secs_f64().into(),
    );
    let got: BTreeMap<String, serde_json::Value> = v["constants"]
        .as_object()
        .expect("constants")
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    assert_eq!(got, want, "constants in vdpg_wire.py");
}
