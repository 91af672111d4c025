//! The integration tests' harness: one place for what several tests need.
//!
//! - [`proc`]: the real `vdpg` binary, signals, a watchdog, and guards that
//!   end a test's children however the test ends;
//! - [`rig`]: the shared-memory pipeline rig (daemon, streamer and producer
//!   processes on a service prefix of their own) and the in-process peers
//!   that speak the wire protocol directly;
//! - [`fixtures`]: fields as files and as wire blocks;
//! - [`gcode`]: the independent G-code safety checker and the reference
//!   G-code of `vdpg plan`.
//!
//! A test names its scratch directory (and its service prefix) after
//! itself with [`test_name!`] / [`scratch!`], the way ripgrep's `rgtest!`
//! does: no two tests share a folder or a prefix, and a leftover folder
//! says which test wrote it.

pub mod fixtures;
pub mod gcode;
pub mod proc;
pub mod rig;

use std::path::PathBuf;

/// The path of the enclosing test function inside the test binary, e.g.
/// `cli::plan_reads_a_field_file` (a `&'static str`).
macro_rules! test_name {
    () => {{
        fn here() {}
        $crate::harness::test_name_of(::std::any::type_name_of_val(&here))
    }};
}

/// A fresh, empty scratch directory named after the enclosing test (see
/// [`scratch_dir`]); `scratch!("sub")` names a sub-folder of it.
macro_rules! scratch {
    () => {
        $crate::harness::scratch_dir(test_name!())
    };
    ($sub:expr) => {
        $crate::harness::scratch_dir(&format!("{}/{}", test_name!(), $sub))
    };
}

/// The test's path from the type name of a function defined in it:
/// `integration::cli::plan_reads_a_field_file::here` (with `{{closure}}`
/// segments where the macro sits in a closure) becomes
/// `cli::plan_reads_a_field_file`.
pub fn test_name_of(type_name: &'static str) -> &'static str {
    let mut s = type_name
        .strip_suffix("::here")
        .expect("a test_name! probe");
    while let Some(t) = s.strip_suffix("::{{closure}}") {
        s = t;
    }
    s.split_once("::").map_or(s, |(_, rest)| rest)
}

/// A fresh, empty directory under the target dir for the test `name`
/// (`::` and `/` in it make sub-folders: `target/tmp/cli/plan_…`).
pub fn scratch_dir(name: &str) -> PathBuf {
    let mut dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    for part in name.split("::").flat_map(|p| p.split('/')) {
        dir.push(part);
    }
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

#[test]
fn test_names_come_from_the_enclosing_function() {
    assert_eq!(
        test_name!(),
        "harness::test_names_come_from_the_enclosing_function"
    );
    let in_closure = || test_name!();
    assert_eq!(in_closure(), test_name!());
    let dir = scratch!("sub");
    assert!(dir.ends_with("harness/test_names_come_from_the_enclosing_function/sub"));
    assert!(dir.is_dir());
}
