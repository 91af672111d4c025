//! The bridge rows of `cargo bench --bench ipc --features bridge`: the
//! same messages over the local shared memory of one prefix (baseline)
//! and across two prefixes joined by two `vdpg bridge` processes over
//! Zenoh on loopback TCP, in the same run.
//!
//! - round trip: a control message out, a status message back (an echo
//!   thread on the far prefix answers with the nonce), 16 and 368 bytes;
//! - throughput: field blocks of 4096 cells (65 640 bytes) one way, from
//!   the first send until the far subscriber has them all.

use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use vdpg_ipc::transport::{self, send_copy, send_slice, Endpoint};
use vdpg_ipc::wire::{
    Cell, ControlMessage, FieldBlockHeader, StatusMessage, CONTROL_HELLO, PROTOCOL_VERSION,
    STATUS_READY,
};

/// A `vdpg bridge` child, stopped with SIGTERM on drop.
struct Bridge(Child);

impl Drop for Bridge {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-TERM", &self.0.id().to_string()])
            .status();
        let _ = self.0.wait();
    }
}

fn bridge(prefix: &str, key: &str, link: (&str, &str)) -> Bridge {
    Bridge(
        Command::new(env!("CARGO_BIN_EXE_vdpg"))
            .args([
                "bridge", "-q", "--prefix", prefix, "--key", key, link.0, link.1,
            ])
            .stdin(Stdio::null())
            .spawn()
            .expect("start vdpg bridge"),
    )
}

/// Answers every control message on `prefix` with a status carrying its
/// nonce, and counts the field blocks that arrive there, until `stop`.
fn far_side(
    prefix: String,
    stop: Arc<AtomicBool>,
    blocks: Arc<AtomicU64>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let ep = Endpoint::open(&prefix, "bench-far").expect("endpoint");
        let control = ep.control_subscriber().expect("control");
        let status = ep.status_publisher().expect("status");
        let field = ep.block_subscriber().expect("blocks");
        while !stop.load(Ordering::Relaxed) {
            let mut idle = true;
            while let Ok(Some(s)) = control.receive() {
                let m = StatusMessage {
                    protocol_version: PROTOCOL_VERSION,
                    kind: STATUS_READY,
                    nonce: s.payload().nonce,
                    ..StatusMessage::default()
                };
                let _ = send_copy(&status, "status", m);
                idle = false;
            }
            while let Ok(Some(_)) = field.receive() {
                blocks.fetch_add(1, Ordering::Relaxed);
                idle = false;
            }
            if idle {
                std::thread::sleep(Duration::from_micros(20));
            }
        }
    })
}

struct Figures {
    round_trip_median: f64,
    round_trip_p99: f64,
    blocks_per_s: f64,
    mib_per_s: f64,
}

/// Round trips and block throughput from `near` to the far side on `far`.
fn measure(near: &str, far: &str, trips: usize, blocks: usize) -> Figures {
    let stop = Arc::new(AtomicBool::new(false));
    let arrived = Arc::new(AtomicU64::new(0));
    let handle = far_side(far.to_owned(), Arc::clone(&stop), Arc::clone(&arrived));
    let ep = Endpoint::open(near, "bench-near").expect("endpoint");
    let control = ep.control_publisher().expect("control");
    let status = ep.status_subscriber().expect("status");
    let field = ep.block_publisher(4096).expect("blocks");
    let ask = |nonce: u64, limit: Duration| -> bool {
        let m = ControlMessage {
            protocol_version: PROTOCOL_VERSION,
            kind: CONTROL_HELLO,
            nonce,
        };
        let _ = send_copy(&control, "control", m);
        let t = Instant::now();
        while t.elapsed() < limit {
            while let Ok(Some(s)) = status.receive() {
                if s.payload().nonce == nonce {
                    return true;
                }
            }
            std::thread::yield_now();
        }
        false
    };
    // Until the far side answers (the bridges link up).
    let mut nonce = 1u64 << 40;
    let up = Instant::now();
    while !ask(nonce, Duration::from_millis(200)) {
        nonce += 1;
        assert!(
            up.elapsed() < Duration::from_secs(30),
            "no answer from {far}"
        );
    }
    let mut rtt = Vec::with_capacity(trips);
    for k in 0..trips as u64 {
        let t = Instant::now();
        assert!(ask(k + 1, Duration::from_secs(10)), "round trip {k} lost");
        rtt.push(t.elapsed().as_secs_f64());
    }
    rtt.sort_by(f64::total_cmp);
    let cells = vec![
        Cell {
            density: 1.0,
            orientation: [1.0, 0.0, 0.0]
        };
        4096
    ];
    let header = FieldBlockHeader {
        protocol_version: PROTOCOL_VERSION,
        ..FieldBlockHeader::default()
    };
    let before = arrived.load(Ordering::Relaxed);
    let t = Instant::now();
    for _ in 0..blocks {
        send_slice(&field, "field block", header, &cells).expect("send");
    }
    while arrived.load(Ordering::Relaxed) < before + blocks as u64 {
        assert!(t.elapsed() < Duration::from_secs(60), "blocks lost");
        std::thread::yield_now();
    }
    let secs = t.elapsed().as_secs_f64();
    stop.store(true, Ordering::Relaxed);
    handle.join().expect("far side");
    let bytes = (blocks * (104 + 16 * 4096)) as f64;
    Figures {
        round_trip_median: rtt[rtt.len() / 2],
        round_trip_p99: rtt[(rtt.len() * 99) / 100],
        blocks_per_s: blocks as f64 / secs,
        mib_per_s: bytes / (1 << 20) as f64 / secs,
    }
}

/// Prints the table; `tag` keeps this run's prefixes apart.
pub fn rows(tag: u32) {
    let (local, a, b) = (format!("bl{tag}"), format!("ba{tag}"), format!("bb{tag}"));
    for p in [&local, &a, &b] {
        for f in transport::files_of_prefix(p) {
            let _ = std::fs::remove_file(f);
        }
    }
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let key = format!("vdpg/bench{tag}");
    let base = measure(&local, &local, 1000, 400);
    let bridged = {
        let _a = bridge(&a, &key, ("--listen", &endpoint));
        let _b = bridge(&b, &key, ("--connect", &endpoint));
        measure(&a, &b, 1000, 400)
    };
    println!();
    println!("| path | round trip median | p99 | field blocks of 4096 cells | throughput |");
    println!("|---|---:|---:|---:|---:|");
    for (name, f) in [
        ("shared memory, one prefix", &base),
        ("two bridges over Zenoh (loopback TCP)", &bridged),
    ] {
        println!(
            "| {name} | {:.1} µs | {:.1} µs | {:.0} /s | {:.0} MiB/s |",
            f.round_trip_median * 1e6,
            f.round_trip_p99 * 1e6,
            f.blocks_per_s,
            f.mib_per_s
        );
    }
    for p in [&local, &a, &b] {
        for f in transport::files_of_prefix(p) {
            let _ = std::fs::remove_file(f);
        }
    }
}
