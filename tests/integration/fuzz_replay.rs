//! The fuzzers' corpus on stable: every committed seed of
//! `fuzz/corpus/<target>/` (crash inputs the fuzzer found included, as
//! regression seeds) and proptest mutations of them go through the same
//! target bodies the cargo-fuzz crate runs (`vdpg::fuzzing`, and
//! `vdpg_ipc::validate::fuzzing` for the IPC decoders); each must return,
//! never panic (docs/reliability.md, "Fuzzing").

use proptest::prelude::*;
use proptest::sample::Index;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use vdpg::fieldio::{write_field_opt, Format, WriteOptions};
use vdpg::fuzzing::Target;
use vdpg::vtk::legacy::LegacyEncoding;
use vdpg::vtk::xml::VtiEncoding;

/// Every target, the planner's and the IPC crate's: `(name, body)`.
fn targets() -> Vec<(&'static str, Target)> {
    let ipc: [(&str, Target); 2] = [
        ("ipc_block", vdpg_ipc::validate::fuzzing::field_block),
        ("ipc_messages", vdpg_ipc::validate::fuzzing::messages),
    ];
    vdpg::fuzzing::TARGETS.iter().copied().chain(ipc).collect()
}

fn corpus_dir(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/corpus")
        .join(target)
}

/// The committed seeds of `target`, sorted by name.
fn seeds(target: &str) -> Vec<(String, Vec<u8>)> {
    let dir = corpus_dir(target);
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("corpus entry").path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&p).expect("read seed"))
        })
        .collect()
}

/// The committed seeds plus, for the field readers, every encoding the
/// writer has of two small fields (the CLI writes only the default ones).
fn pool(target: &str) -> Vec<Vec<u8>> {
    let mut out: Vec<Vec<u8>> = seeds(target).into_iter().map(|s| s.1).collect();
    let format = match target {
        "field_json" => Some(Format::Json),
        "field_vtk" => Some(Format::Vtk),
        "field_vti" => Some(Format::Vti),
        "field_snapshot" => Some(Format::Snapshot),
        _ => None,
    };
    if let Some(format) = format {
        let small = vdpg::fieldio::read_field(
            &std::fs::read(corpus_dir("field_json").join("small.json")).unwrap(),
            Format::Json,
            &Default::default(),
        )
        .expect("small.json seed is a valid field");
        for vtk in [LegacyEncoding::Ascii, LegacyEncoding::Binary] {
            for vti in [
                VtiEncoding::Ascii,
                VtiEncoding::Base64,
                VtiEncoding::Base64Zlib,
            ] {
                out.push(write_field_opt(&small, format, &WriteOptions { vtk, vti }));
            }
        }
    }
    out
}

fn body(target: &str) -> fn(&[u8]) {
    targets()
        .into_iter()
        .find(|(n, _)| *n == target)
        .map(|t| t.1)
        .unwrap_or_else(|| panic!("no target {target}"))
}

/// Every corpus folder belongs to a target and every target has seeds.
#[test]
fn every_target_has_a_seed_corpus() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    let mut dirs: Vec<String> = std::fs::read_dir(&root)
        .expect("fuzz/corpus")
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    dirs.sort();
    let mut names: Vec<String> = targets().iter().map(|t| t.0.to_owned()).collect();
    names.sort();
    assert_eq!(dirs, names, "fuzz/corpus folders and the fuzz targets");
    for (name, _) in targets() {
        assert!(!seeds(name).is_empty(), "no seeds for {name}");
        assert!(
            root.parent()
                .unwrap()
                .join("fuzz_targets")
                .join(format!("{name}.rs"))
                .is_file(),
            "no fuzz/fuzz_targets/{name}.rs"
        );
    }
}

/// Every committed seed, by file name (crash regressions included).
#[test]
fn every_seed_returns_without_panicking() {
    let mut failed = Vec::new();
    let mut total = 0;
    for (name, run) in targets() {
        for (file, bytes) in seeds(name) {
            total += 1;
            if catch_unwind(AssertUnwindSafe(|| run(&bytes))).is_err() {
                failed.push(format!("fuzz/corpus/{name}/{file}"));
            }
        }
    }
    assert!(total > 0);
    assert!(failed.is_empty(), "panicked on: {failed:?}");
}

/// One byte-level edit, as libFuzzer's simplest mutators make them.
#[derive(Debug, Clone)]
enum Edit {
    Flip(Index, u8),
    Set(Index, u8),
    Insert(Index, u8),
    Remove(Index),
    Truncate(Index),
    Duplicate(Index, Index),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<Index>(), 1u8..=255).prop_map(|(i, b)| Edit::Flip(i, b)),
        (any::<Index>(), any::<u8>()).prop_map(|(i, b)| Edit::Set(i, b)),
        (any::<Index>(), any::<u8>()).prop_map(|(i, b)| Edit::Insert(i, b)),
        any::<Index>().prop_map(Edit::Remove),
        any::<Index>().prop_map(Edit::Truncate),
        (any::<Index>(), any::<Index>()).prop_map(|(a, b)| Edit::Duplicate(a, b)),
    ]
}

fn apply(bytes: &mut Vec<u8>, e: &Edit) {
    let n = bytes.len();
    match e {
        Edit::Insert(i, b) => bytes.insert(i.index(n + 1), *b),
        _ if n == 0 => {}
        Edit::Flip(i, b) => bytes[i.index(n)] ^= b,
        Edit::Set(i, b) => bytes[i.index(n)] = *b,
        Edit::Remove(i) => {
            bytes.remove(i.index(n));
        }
        Edit::Truncate(i) => bytes.truncate(i.index(n)),
        Edit::Duplicate(a, b) => {
            // Copy a run of up to 16 bytes to another place.
            let (from, to) = (a.index(n), b.index(n));
            let run: Vec<u8> = bytes[from..(from + 16).min(n)].to_vec();
            bytes.splice(to..to, run);
        }
    }
}

fn mutate_and_run(target: &str, seed: Index, edits: &[Edit]) -> Result<(), TestCaseError> {
    let pool = pool(target);
    let mut bytes = pool[seed.index(pool.len())].clone();
    for e in edits {
        apply(&mut bytes, e);
    }
    let run = body(target);
    prop_assert!(
        catch_unwind(AssertUnwindSafe(|| run(&bytes))).is_ok(),
        "{target} panicked on {} bytes: {:?}",
        bytes.len(),
        String::from_utf8_lossy(&bytes[..bytes.len().min(2000)])
    );
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_json_fields(seed: Index, edits in prop::collection::vec(edit(), 1..8)) {
        mutate_and_run("field_json", seed, &edits)?;
    }

    #[test]
    fn mutated_legacy_vtk(seed: Index, edits in prop::collection::vec(edit(), 1..8)) {
        mutate_and_run("field_vtk", seed, &edits)?;
    }

    #[test]
    fn mutated_vti(seed: Index, edits in prop::collection::vec(edit(), 1..8)) {
        mutate_and_run("field_vti", seed, &edits)?;
    }

    #[test]
    fn mutated_snapshots(seed: Index, edits in prop::collection::vec(edit(), 1..8)) {
        mutate_and_run("field_snapshot", seed, &edits)?;
    }

    #[test]
    fn mutated_field_blocks(seed: Index, edits in prop::collection::vec(edit(), 1..8)) {
        mutate_and_run("ipc_block", seed, &edits)?;
    }

    #[test]
    fn mutated_messages(seed: Index, edits in prop::collection::vec(edit(), 1..8)) {
        mutate_and_run("ipc_messages", seed, &edits)?;
    }

    #[test]
    fn mutated_gcode(seed: Index, edits in prop::collection::vec(edit(), 1..8)) {
        mutate_and_run("gcode_read", seed, &edits)?;
    }

    #[test]
    fn mutated_configs(seed: Index, edits in prop::collection::vec(edit(), 1..8)) {
        mutate_and_run("config_toml", seed, &edits)?;
    }

    #[test]
    fn mutated_printer_profiles(seed: Index, edits in prop::collection::vec(edit(), 1..8)) {
        mutate_and_run("printer_toml", seed, &edits)?;
    }
}
