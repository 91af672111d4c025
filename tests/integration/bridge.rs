//! The pipeline across two "hosts" over Zenoh (`vdpg bridge`, feature
//! `bridge`): two service prefixes on this machine stand in for two hosts,
//! each with its bridge, linked over loopback only (multicast scouting
//! off). The streamed G-code must equal `vdpg plan`'s byte for byte, the
//! producer must get its verdict through the link, and a streamer behind
//! a link that drops must resync to the complete G-code.

use crate::harness::fixtures::write_block;
use crate::harness::proc::{signal, Signal};
use crate::harness::rig::Pipeline;
use std::net::TcpListener;
use std::process::Command;
use std::time::Duration;

/// A TCP port on loopback that was free a moment ago.
fn free_port() -> u16 {
    let l = TcpListener::bind("127.0.0.1:0").expect("bind");
    l.local_addr().expect("address").port()
}

/// Host A's bridge listens, host B's connects: `extra` are the flags of
/// both (TLS), `scheme` the link's (`tcp` or `tls`). The key root is the
/// test's own (first prefix), so parallel tests never meet.
fn start_bridges(p: &mut Pipeline, a: &str, b: &str, scheme: &str, extra: &[&str]) -> String {
    let endpoint = format!("{scheme}/127.0.0.1:{}", free_port());
    let key = format!("vdpg/{a}");
    let common = [&["bridge", "--key", &key][..], extra].concat();
    p.spawn_on(
        a,
        "bridge-a",
        &[&common[..], &["--listen", &endpoint]].concat(),
    );
    p.spawn_on(
        b,
        "bridge-b",
        &[&common[..], &["--connect", &endpoint]].concat(),
    );
    endpoint
}

/// The daemon (`serve`) on `daemon`, a streamer (`stream`, once) on
/// `streamer`, `vdpg publish field.json` on `producer`: the producer's
/// verdict is "accepted" and the streamed `out.gcode` is `want`.
fn publish_and_stream(p: &mut Pipeline, producer: &str, daemon: &str, streamer: &str, want: &str) {
    p.spawn_on(daemon, "serve", &["serve"]);
    p.spawn_on(streamer, "stream", &["stream", "-o", "out.gcode", "--once"]);
    let published = p.run_on(
        producer,
        "publish",
        &["publish", "--field", "field.json", "--timeout", "30"],
    );
    assert!(published.success(), "{}", p.logs());
    let said = p.read("publish.out");
    assert!(said.contains("accepted by the daemon"), "{}", p.logs());
    assert!(p.wait("stream").success(), "{}", p.logs());
    let got = p.read("out.gcode");
    assert!(got == want, "streamed G-code differs\n{}", p.logs());
}

/// SIGTERM to `names`; each must exit 0.
fn stop(p: &mut Pipeline, names: &[&str]) {
    for n in names {
        signal(p.pid(n), Signal::Term);
    }
    for n in names {
        assert!(
            p.wait(n).success(),
            "{n} did not stop cleanly\n{}",
            p.logs()
        );
    }
}

/// Producer on A; the daemon on B with the streamer, or on A with the
/// producer (the streamer then alone on B): the G-code streamed on B is
/// `vdpg plan`'s, and the producer's verdict ("accepted") crossed the
/// link in the first layout.
#[test]
fn the_pipeline_across_two_bridges_streams_the_plan_byte_identical() {
    for daemon_on_a in [false, true] {
        let mut p = Pipeline::new(&format!("{}/{daemon_on_a}", test_name!()));
        let a = p.prefix().to_owned();
        let b = p.add_prefix("b");
        write_block(&p.dir, "field.json", [24, 8, 4], 2.0);
        let want = p.reference_gcode("field.json");
        start_bridges(&mut p, &a, &b, "tcp", &[]);
        publish_and_stream(&mut p, &a, if daemon_on_a { &a } else { &b }, &b, &want);
        let warned = p.log("bridge-a");
        assert!(warned.contains("not authenticated"), "{warned}");
        // A second bridge on a bridged prefix would double every message.
        let second = p.run_on(
            &a,
            "bridge-twice",
            &["bridge", "--listen", "tcp/127.0.0.1:0"],
        );
        assert!(!second.success());
        let said = p.log("bridge-twice");
        assert!(said.contains("another vdpg bridge (pid"), "{said}");
        stop(&mut p, &["serve", "bridge-a", "bridge-b"]);
        let moved = p.log("bridge-b");
        assert!(moved.contains("stopping after"), "{moved}");
    }
}

/// The daemon on A, a streamer on B: B's bridge is killed (SIGKILL), a new
/// generation is planned and its segments sent while the link is down,
/// and the bridge restarted: the streamer notices the gap (heartbeat),
/// resyncs through the new link and writes the complete G-code of the new
/// generation, byte for byte.
#[test]
fn a_streamer_behind_a_killed_bridge_resyncs_to_the_complete_gcode() {
    let mut p = Pipeline::new(test_name!());
    let a = p.prefix().to_owned();
    let b = p.add_prefix("b");
    write_block(&p.dir, "one.json", [24, 8, 4], 2.0);
    write_block(&p.dir, "two.json", [30, 10, 3], 2.0);
    let one = p.reference_gcode("one.json");
    let two = p.reference_gcode("two.json");
    let endpoint = start_bridges(&mut p, &a, &b, "tcp", &[]);
    p.spawn_on(&a, "serve", &["serve"]);
    p.spawn_on(&b, "stream", &["stream", "-o", "live.gcode"]);
    let published = p.run_on(&a, "publish1", &["publish", "--field", "one.json"]);
    assert!(published.success(), "{}", p.logs());
    p.wait_for_text(
        "generation 1 on B",
        "live.gcode",
        &one,
        Duration::from_secs(30),
    );

    // The link goes down, and generation 2 is planned and its segments
    // sent into it: they are lost beyond A.
    signal(p.pid("bridge-b"), Signal::Kill);
    let _ = p.wait("bridge-b");
    let published = p.run_on(&a, "publish2", &["publish", "--field", "two.json"]);
    assert!(published.success(), "{}", p.logs());
    let dir = p.dir.clone();
    p.wait_until("generation 2 planned on A", Duration::from_secs(30), || {
        plan_generation(&dir, &a) >= 2
    });
    let key = format!("vdpg/{a}");
    p.spawn_on(
        &b,
        "bridge-b2",
        &["bridge", "--key", &key, "--connect", &endpoint],
    );
    p.wait_for_text(
        "generation 2 on B",
        "live.gcode",
        &two,
        Duration::from_secs(30),
    );
    let streamed = p.log("stream");
    assert!(streamed.contains("resyncing"), "no resync: {streamed}");
    stop(&mut p, &["stream", "serve", "bridge-a", "bridge-b2"]);
}

/// `vdpg status --json` on `prefix`, as the child `name`.
fn status_on(p: &mut Pipeline, prefix: &str, name: &str) -> serde_json::Value {
    let ok = p.run_on(prefix, name, &["status", "--json", "--timeout", "30"]);
    assert!(ok.success(), "{}", p.logs());
    serde_json::from_str(&p.read(&format!("{name}.out"))).expect("status JSON")
}

/// The daemon's plan generation on `prefix` (`vdpg status --json` run in
/// `dir` outside the rig, which the caller's poll borrows); 0 without an
/// answer.
fn plan_generation(dir: &std::path::Path, prefix: &str) -> u64 {
    let out = crate::harness::proc::vdpg(dir, &["status", "--json", "--prefix", prefix]);
    serde_json::from_slice::<serde_json::Value>(&out.stdout)
        .ok()
        .and_then(|s| s["plan_generation"].as_u64())
        .unwrap_or(0)
}

/// Whether `openssl` runs; under `CI=true` its absence fails the test.
fn openssl_ready() -> bool {
    let ok = Command::new("openssl")
        .arg("version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok && std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!(
            "CI=true but openssl is not installed (the TLS test makes its certificates with it)"
        );
    }
    if !ok {
        eprintln!("openssl not available: skipped");
    }
    ok
}

/// `openssl ARGS` in `dir`; panics with its output on failure.
fn openssl(dir: &std::path::Path, args: &[&str]) {
    let out = Command::new("openssl")
        .args(args)
        .current_dir(dir)
        .output()
        .expect("openssl");
    assert!(
        out.status.success(),
        "openssl {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A new P-256 private key in `file`.
fn ec_key(dir: &std::path::Path, file: &str) {
    openssl(
        dir,
        &[
            "ecparam",
            "-name",
            "prime256v1",
            "-genkey",
            "-noout",
            "-out",
            file,
        ],
    );
}

/// A certificate authority `NAME-ca.pem` and a certificate `NAME.pem`
/// (key `NAME.key`) it signed for 127.0.0.1 / localhost.
fn authority_and_certificate(dir: &std::path::Path, name: &str) {
    let ca_key = format!("{name}-ca.key");
    let ca = format!("{name}-ca.pem");
    let (key, csr, cert) = (
        format!("{name}.key"),
        format!("{name}.csr"),
        format!("{name}.pem"),
    );
    ec_key(dir, &ca_key);
    openssl(
        dir,
        &[
            "req",
            "-x509",
            "-new",
            "-key",
            &ca_key,
            "-days",
            "2",
            "-subj",
            &format!("/CN={name} CA"),
            "-out",
            &ca,
        ],
    );
    ec_key(dir, &key);
    openssl(
        dir,
        &[
            "req",
            "-new",
            "-key",
            &key,
            "-subj",
            "/CN=localhost",
            "-out",
            &csr,
        ],
    );
    std::fs::write(
        dir.join("san.ext"),
        "subjectAltName=IP:127.0.0.1,DNS:localhost\nextendedKeyUsage=serverAuth,clientAuth\n",
    )
    .unwrap();
    openssl(
        dir,
        &[
            "x509",
            "-req",
            "-in",
            &csr,
            "-CA",
            &ca,
            "-CAkey",
            &ca_key,
            "-CAcreateserial",
            "-days",
            "2",
            "-extfile",
            "san.ext",
            "-out",
            &cert,
        ],
    );
}

/// Mutual TLS between the bridges with certificates from files: the
/// pipeline streams the plan byte-identical and the bridges do not warn;
/// a bridge whose certificate another authority signed is refused (the
/// producer's hello is never answered, the daemon accepts nothing more).
#[test]
fn a_mutual_tls_link_carries_the_pipeline_and_a_foreign_certificate_is_refused() {
    if !openssl_ready() {
        return;
    }
    let mut p = Pipeline::new(test_name!());
    let a = p.prefix().to_owned();
    let b = p.add_prefix("b");
    authority_and_certificate(&p.dir, "good");
    authority_and_certificate(&p.dir, "rogue");
    write_block(&p.dir, "field.json", [24, 8, 4], 2.0);
    let want = p.reference_gcode("field.json");
    let tls = [
        "--tls-ca",
        "good-ca.pem",
        "--tls-cert",
        "good.pem",
        "--tls-key",
        "good.key",
        "--mtls",
    ];
    let endpoint = start_bridges(&mut p, &a, &b, "tls", &tls);
    publish_and_stream(&mut p, &a, &b, &b, &want);
    assert!(
        p.read("out.gcode") == want,
        "streamed G-code differs\n{}",
        p.logs()
    );
    for n in ["bridge-a", "bridge-b"] {
        assert!(!p.log(n).contains("not authenticated"), "{}", p.log(n));
    }

    let before = status_on(&mut p, &b, "status1");
    // B again, trusting the right authority but with a rogue certificate.
    signal(p.pid("bridge-b"), Signal::Term);
    assert!(p.wait("bridge-b").success(), "{}", p.logs());
    let key = format!("vdpg/{a}");
    let rogue = [
        "bridge",
        "--key",
        &key,
        "--connect",
        &endpoint,
        "--tls-ca",
        "good-ca.pem",
        "--tls-cert",
        "rogue.pem",
        "--tls-key",
        "rogue.key",
        "--mtls",
    ];
    p.spawn_on(&b, "bridge-rogue", &rogue);
    let refused = p.run_on(
        &a,
        "publish2",
        &["publish", "--field", "field.json", "--timeout", "3"],
    );
    assert!(
        !refused.success(),
        "published through a rogue link\n{}",
        p.logs()
    );
    let after = status_on(&mut p, &b, "status2");
    assert_eq!(after["accepted_generation"], 1, "{after}");
    assert_eq!(
        after["blocks_received"], before["blocks_received"],
        "{after}"
    );
    stop(&mut p, &["serve", "bridge-a", "bridge-rogue"]);
}

/// The Python producer of examples/python (written from docs/ipc.md,
/// PyPI iceoryx2) publishes on host A unchanged; the daemon on B plans
/// it and the streamer writes `vdpg plan`'s G-code.
#[test]
fn a_python_producer_publishes_through_the_bridge_unchanged() {
    if !crate::python_producer::python_ready() {
        return;
    }
    let mut p = Pipeline::new(test_name!());
    let a = p.prefix().to_owned();
    let b = p.add_prefix("b");
    write_block(&p.dir, "field.json", [24, 8, 4], 2.0);
    let want = p.reference_gcode("field.json");
    start_bridges(&mut p, &a, &b, "tcp", &[]);
    p.spawn_on(&b, "serve", &["serve"]);
    p.spawn_on(&b, "stream", &["stream", "-o", "out.gcode", "--once"]);
    let mut cmd = Command::new("python3");
    cmd.env("PYTHONDONTWRITEBYTECODE", "1")
        .arg(crate::python_producer::producer_script())
        .args([
            "replay",
            "field.json",
            "--prefix",
            &a,
            "--block-elements",
            "64",
        ]);
    p.spawn_command("python", cmd);
    assert!(p.wait("python").success(), "{}", p.logs());
    assert!(
        p.read("python.out").contains("accepted by the daemon"),
        "{}",
        p.logs()
    );
    assert!(p.wait("stream").success(), "{}", p.logs());
    assert!(
        p.read("out.gcode") == want,
        "streamed G-code differs\n{}",
        p.logs()
    );
    stop(&mut p, &["serve", "bridge-a", "bridge-b"]);
}

/// The daemon validates what arrives from the network as it validates
/// shared memory: a raw producer on A sends, through the bridges, a block
/// with a NaN and one of the wrong length; each is rejected with its
/// reason (the rejection comes back through the link), and the good
/// generation after them is planned.
#[test]
fn blocks_from_the_network_are_validated_by_the_daemon() {
    use crate::harness::fixtures::{block_header, solid_cells};
    use crate::harness::rig::RawProducer;
    use vdpg_ipc::wire::{FieldBlockHeader, STATUS_PLANNED, STATUS_REJECTED};
    let mut p = Pipeline::new(test_name!());
    let a = p.prefix().to_owned();
    let b = p.add_prefix("b");
    start_bridges(&mut p, &a, &b, "tcp", &[]);
    p.spawn_on(&b, "serve", &["serve"]);
    let (producer, ready) = RawProducer::connect(&a);
    assert_eq!(ready.rejected_count, 0);
    let (nx, ny, nz) = (10u32, 4u32, 1u32);
    let good = FieldBlockHeader {
        field_id: 7,
        ..block_header([nx, ny, nz], 4.0)
    };
    let cells = solid_cells((nx * ny) as usize, [1.0, 0.0, 0.0]);
    let mut nan = cells.clone();
    nan[3].orientation[1] = f32::NAN;
    for (k, (what, c, reason)) in [
        ("NaN", nan, "cell 3"),
        ("wrong length", cells[1..].to_vec(), "payload has"),
    ]
    .into_iter()
    .enumerate()
    {
        producer.send(good, &c);
        let s = producer.status_until(|s| s.rejected_count == k as u64 + 1);
        assert_eq!(s.kind, STATUS_REJECTED, "{what}");
        assert!(
            s.message_text().contains(reason),
            "{what}: {:?}",
            s.message_text()
        );
    }
    let next = FieldBlockHeader {
        generation: 2,
        ..good
    };
    producer.send(next, &cells);
    let s = producer.status_until(|s| s.kind == STATUS_PLANNED);
    assert_eq!((s.accepted_field_id, s.plan_generation), (7, 1), "{s:?}");
    drop(producer);
    stop(&mut p, &["serve", "bridge-a", "bridge-b"]);
}
