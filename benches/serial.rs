//! Throughput of the serial sink (`vdpg send --to serial:`) against the
//! virtual printer on a pseudo-terminal, in lines per second, as `vdpg
//! send` measures it (handshake answered → closing probe answered).
//!
//! ```sh
//! cargo bench --bench serial            # 20,000 lines per run
//! VDPG_SERIAL_LINES=5000 cargo bench --bench serial
//! ```
//!
//! A plain binary (no criterion): each configuration is one print; the
//! figures go in docs/streaming.md. Run it on a quiet machine.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

fn main() {
    let exe = env!("CARGO_BIN_EXE_vdpg");
    let lines: usize = std::env::var("VDPG_SERIAL_LINES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_000);
    let dir = std::env::temp_dir().join(format!("vdpg-serial-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("bench dir");
    let mut text = String::from("G28\n");
    for i in 0..lines - 1 {
        text += &format!(
            "G1 X{}.{} Y{}.{} E{}.{:03} F3000\n",
            i % 200,
            i % 10,
            i % 180,
            i % 7,
            i / 100,
            i % 1000
        );
    }
    let file = dir.join("bench.gcode");
    std::fs::write(&file, &text).expect("write G-code");
    let cases: [(&str, &str, &[&str]); 6] = [
        ("clean", "1", &[]),
        ("clean", "4", &[]),
        (
            "1% checksum/line/resend",
            "1",
            &[
                "--random-rate",
                "0.01",
                "--random-kinds",
                "checksum,line-number,resend",
            ],
        ),
        (
            "1% checksum/line/resend",
            "4",
            &[
                "--random-rate",
                "0.01",
                "--random-kinds",
                "checksum,line-number,resend",
            ],
        ),
        (
            "5% checksum/line/resend",
            "4",
            &[
                "--random-rate",
                "0.05",
                "--random-kinds",
                "checksum,line-number,resend",
            ],
        ),
        (
            "0.1% dropped ok (poll-after 0.1 s)",
            "4",
            &["--random-rate", "0.001", "--random-kinds", "drop-ok"],
        ),
    ];
    println!("{lines} lines per print; rate as `vdpg send` reports it");
    println!("{:<36} {:>6}  summary", "faults", "window");
    for (name, window, printer_args) in cases {
        let mut printer = Command::new(exe)
            .args(["virtual-printer", "--no-reset", "--seed", "3"])
            .args(printer_args)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn the virtual printer");
        let mut tty = String::new();
        BufReader::new(printer.stdout.take().unwrap())
            .read_line(&mut tty)
            .expect("terminal path");
        let out = Command::new(exe)
            .args(["send"])
            .arg(&file)
            .args([
                "--to",
                &format!("serial:{}", tty.trim()),
                "--window",
                window,
                "--poll-after",
                "0.1",
            ])
            .output()
            .expect("run vdpg send");
        let _ = printer.wait();
        let err = String::from_utf8_lossy(&out.stderr);
        let summary = err
            .lines()
            .find(|l| l.contains("done:"))
            .unwrap_or_else(|| panic!("no summary: {err}"));
        println!(
            "{name:<36} {window:>6}  {}",
            summary.trim_start_matches("vdpg: done: ")
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
