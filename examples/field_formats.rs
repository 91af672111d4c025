//! Writes and reads one field in every format and encoding, checks that each
//! reads back bit for bit, and prints size and time:
//!
//! ```text
//! cargo run --release --example field_formats -- [N]
//! ```
//!
//! The field is the `bench3d` case on an `N × N × N` grid (default 100, i.e.
//! 10⁶ elements). Times are the best of three runs of each step.

use std::time::Instant;
use vdpg::fieldio::{read_field, write_field_opt, Format, ReadOptions, WriteOptions};
use vdpg::vtk::legacy::LegacyEncoding;
use vdpg::vtk::xml::VtiEncoding;

fn best<T>(mut f: impl FnMut() -> T) -> (T, f64) {
    let mut out = None;
    let mut t_best = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        let r = f();
        t_best = t_best.min(t.elapsed().as_secs_f64());
        out = Some(r);
    }
    (out.expect("ran"), t_best)
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|a| a.parse().expect("N must be a number"))
        .unwrap_or(100);
    let field = vdpg::cases::bench3d(n, n, n, 1.0).expect("bench3d field");
    println!(
        "bench3d {n}×{n}×{n} = {} elements",
        field.grid().element_count()
    );
    println!(
        "{:<22} {:>12} {:>10} {:>10}",
        "format", "bytes", "write s", "read s"
    );
    let d = WriteOptions::default();
    let cases = [
        ("json", Format::Json, d),
        (
            "vtk ascii",
            Format::Vtk,
            WriteOptions {
                vtk: LegacyEncoding::Ascii,
                ..d
            },
        ),
        ("vtk binary", Format::Vtk, d),
        (
            "vti ascii",
            Format::Vti,
            WriteOptions {
                vti: VtiEncoding::Ascii,
                ..d
            },
        ),
        (
            "vti base64",
            Format::Vti,
            WriteOptions {
                vti: VtiEncoding::Base64,
                ..d
            },
        ),
        ("vti base64+zlib", Format::Vti, d),
        ("vdpg snapshot", Format::Snapshot, d),
    ];
    for (name, format, options) in cases {
        let (bytes, tw) = best(|| write_field_opt(&field, format, &options));
        let (back, tr) = best(|| read_field(&bytes, format, &ReadOptions::default()));
        let back = back.unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(back == field, "{name}: read back a different field");
        println!("{name:<22} {:>12} {tw:>10.3} {tr:>10.3}", bytes.len());
    }
}
