//! `vdpg bridge`: carries a pipeline's services between the local iceoryx2
//! services of one prefix and Zenoh key expressions, in both directions,
//! so a producer, the daemon and a streamer may run on different hosts
//! (docs/distributed.md). Every message crosses as its wire bytes
//! (`vdpg_ipc::codec`, the layout of docs/ipc.md): the bridge does not
//! interpret the protocol, and the daemon validates what arrives from the
//! network as it validates shared memory.
//!
//! Each bridge forwards what local peers publish (not what it published
//! itself) to `KEY/<service>`, and publishes locally what other Zenoh
//! sessions put there (never its own puts). Zenoh delivers reliably and in
//! order over one link while it is up; what is sent while the link is down
//! is lost, and the pipeline's own recovery (sequence numbers, heartbeat
//! tail gap, resync; the producer's verdict) restores the state.

use crate::args::PipelineArgs;
use crate::exit::{Code, Failure, EXIT_FAILURE, EXIT_INPUT};
use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::{Duration, Instant};
use vdpg_ipc::codec;
use vdpg_ipc::transport::{
    self, BlockPublisher, BlockSubscriber, ControlPublisher, ControlSubscriber, Endpoint,
    HeartbeatPublisher, HeartbeatSubscriber, Notifier, SegmentPublisher, SegmentSubscriber,
    StatusPublisher, StatusSubscriber, StuckPeers,
};
use zenoh::Wait;

/// One pipeline service the bridge can carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, ValueEnum)]
pub(crate) enum Service {
    /// Field blocks (producer → daemon).
    Field,
    /// Path segments (daemon → streamers).
    Segments,
    /// Control requests: hello, resync (peers → daemon).
    Control,
    /// Status messages (daemon → peers).
    Status,
    /// Heartbeats (daemon → streamers).
    Heartbeat,
}

impl Service {
    const ALL: [Service; 5] = [
        Service::Field,
        Service::Segments,
        Service::Control,
        Service::Status,
        Service::Heartbeat,
    ];

    /// The last chunk of its key expression.
    fn key(self) -> &'static str {
        match self {
            Service::Field => "field",
            Service::Segments => "segments",
            Service::Control => "control",
            Service::Status => "status",
            Service::Heartbeat => "heartbeat",
        }
    }
}

/// Zenoh's session mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum Mode {
    /// Connects to other peers directly (and listens for them).
    Peer,
    /// Connects to one router or peer only.
    Client,
}

#[derive(Args)]
pub(crate) struct BridgeArgs {
    #[command(flatten)]
    pub pipeline: PipelineArgs,
    /// Key expression root on Zenoh: the bridges of one pipeline use the
    /// same root (its services are ROOT/field, ROOT/segments, …).
    #[arg(long, default_value = "vdpg/pipeline", value_name = "ROOT")]
    key: String,
    /// Zenoh's session mode (default peer, or the `--zenoh-config`
    /// file's).
    #[arg(long, value_enum)]
    mode: Option<Mode>,
    /// Endpoint to connect to, e.g. `tcp/10.0.0.2:7447` or
    /// `tls/printer.local:7447` (repeatable). Reconnects after a drop.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Endpoint to listen on, e.g. `tcp/0.0.0.0:7447` (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Find peers by UDP multicast scouting (off unless asked, here or in
    /// the `--zenoh-config` file: only the endpoints given are used, so
    /// nothing leaves the hosts named).
    #[arg(long)]
    scout: bool,
    /// The services carried (comma-separated; default all).
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "field,segments,control,status,heartbeat"
    )]
    services: Vec<Service>,
    /// Key expressions the bridge may carry (repeatable); a service whose
    /// key is not inside one of them is not carried. Default: everything
    /// under ROOT.
    #[arg(long, value_name = "KEYEXPR")]
    allow: Vec<String>,
    /// TLS: the certificate authority (PEM) that signed the peers'
    /// certificates.
    #[arg(long, value_name = "PEM")]
    tls_ca: Option<PathBuf>,
    /// TLS: this bridge's certificate (PEM), for listening and, with
    /// `--mtls`, for connecting.
    #[arg(long, value_name = "PEM")]
    tls_cert: Option<PathBuf>,
    /// TLS: the private key (PEM) of `--tls-cert`.
    #[arg(long, value_name = "PEM")]
    tls_key: Option<PathBuf>,
    /// Mutual TLS: both ends present certificates signed by `--tls-ca`.
    #[arg(long)]
    mtls: bool,
    /// A Zenoh configuration file (JSON5, see config/zenoh-bridge.json5)
    /// applied first; the flags above override its keys.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
}

pub(crate) fn run(args: BridgeArgs) -> std::result::Result<(), Failure> {
    args.pipeline.init_log();
    let plan = Plan::of(&args).code(EXIT_INPUT)?;
    let config = zenoh_config(&args).code(EXIT_INPUT)?;
    let authenticated = all_tls(&config);
    bridge(&args, &plan, config, authenticated).code(EXIT_FAILURE)
}

/// Whether the configuration has an endpoint and every one (connect and
/// listen, of every mode) is `tls/` or `quic/` (TLS).
fn all_tls(c: &zenoh::Config) -> bool {
    fn strings(v: &serde_json::Value, out: &mut Vec<String>) {
        match v {
            serde_json::Value::String(s) => out.push(s.clone()),
            serde_json::Value::Array(a) => a.iter().for_each(|x| strings(x, out)),
            serde_json::Value::Object(m) => m.values().for_each(|x| strings(x, out)),
            _ => {}
        }
    }
    let mut all = Vec::new();
    for key in ["connect/endpoints", "listen/endpoints"] {
        if let Some(v) = c
            .get_json(key)
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        {
            strings(&v, &mut all);
        }
    }
    // Locator groups ({"strategy": …, "locators": […]}) hold a strategy
    // word besides the endpoints.
    all.retain(|e| e.contains('/'));
    !all.is_empty()
        && all
            .iter()
            .all(|e| e.starts_with("tls/") || e.starts_with("quic/"))
}

/// What the flags ask for, checked.
#[derive(Debug)]
struct Plan {
    /// Each carried service with its key.
    services: Vec<(Service, String)>,
}

impl Plan {
    fn of(args: &BridgeArgs) -> Result<Self> {
        let root = zenoh::key_expr::KeyExpr::try_from(args.key.as_str())
            .map_err(|e| anyhow!("--key {:?} is not a key expression: {e}", args.key))?;
        if root.as_str().contains('*') || root.as_str().contains('$') {
            bail!(
                "--key {:?} must be a plain key, without wildcards",
                args.key
            );
        }
        let allow: Vec<zenoh::key_expr::KeyExpr<'static>> = args
            .allow
            .iter()
            .map(|a| {
                zenoh::key_expr::KeyExpr::try_from(a.clone())
                    .map_err(|e| anyhow!("--allow {a:?} is not a key expression: {e}"))
            })
            .collect::<Result<_>>()?;
        let mut services = Vec::new();
        for s in Service::ALL {
            if !args.services.contains(&s) {
                continue;
            }
            let key = format!("{}/{}", root.as_str(), s.key());
            let k = zenoh::key_expr::KeyExpr::try_from(key.as_str())
                .map_err(|e| anyhow!("{key:?} is not a key expression: {e}"))?;
            if allow.is_empty() || allow.iter().any(|a| a.includes(&k)) {
                services.push((s, key));
            }
        }
        if services.is_empty() {
            bail!(
                "no service left to carry (--services {:?}, --allow {:?})",
                args.services,
                args.allow
            );
        }
        let tls = |e: &String| e.starts_with("tls/") || e.starts_with("quic/");
        // With a configuration file, its TLS keys may hold what the flags
        // would (Zenoh then says what is missing when it opens the link).
        let file = args.zenoh_config.is_some();
        if !file && args.connect.iter().chain(&args.listen).any(tls) && args.tls_ca.is_none() {
            bail!(
                "a tls/ endpoint needs --tls-ca (and --tls-cert/--tls-key to listen or for --mtls)"
            );
        }
        if !file
            && args.listen.iter().any(tls)
            && (args.tls_cert.is_none() || args.tls_key.is_none())
        {
            bail!("listening on tls/ needs --tls-cert and --tls-key");
        }
        if !file && args.mtls && (args.tls_cert.is_none() || args.tls_key.is_none()) {
            bail!("--mtls needs --tls-cert and --tls-key");
        }
        for (flag, path) in [
            ("--tls-ca", &args.tls_ca),
            ("--tls-cert", &args.tls_cert),
            ("--tls-key", &args.tls_key),
            ("--zenoh-config", &args.zenoh_config),
        ] {
            if let Some(p) = path {
                crate::files::read_input(p)
                    .with_context(|| format!("cannot read {flag} {}", p.display()))?;
            }
        }
        Ok(Self { services })
    }
}

/// The Zenoh configuration: the file (if any), then the flags.
fn zenoh_config(args: &BridgeArgs) -> Result<zenoh::Config> {
    let file = args.zenoh_config.is_some();
    let mut c = match &args.zenoh_config {
        Some(p) => zenoh::Config::from_file(p)
            .map_err(|e| anyhow!("cannot read Zenoh configuration {}: {e}", p.display()))?,
        None => zenoh::Config::default(),
    };
    let json = |v: serde_json::Value| v.to_string();
    let mut set = |key: &str, value: String| -> Result<()> {
        c.insert_json5(key, &value)
            .map_err(|e| anyhow!("Zenoh configuration {key} = {value}: {e}"))
    };
    // Without a file, the flags are the whole configuration; with one,
    // only the flags given override it.
    let mode = match (args.mode, file) {
        (Some(m), _) => Some(m),
        (None, false) => Some(Mode::Peer),
        (None, true) => None,
    };
    if let Some(m) = mode {
        set("mode", json(mode_name(m).into()))?;
    }
    if args.scout || !file {
        set("scouting/multicast/enabled", args.scout.to_string())?;
    }
    if !args.connect.is_empty() || !file {
        set("connect/endpoints", json(args.connect.clone().into()))?;
    }
    if !args.listen.is_empty() || !file {
        set("listen/endpoints", json(args.listen.clone().into()))?;
    }
    // Start without waiting for the other side, and keep trying in the
    // background (an unbounded timeout with exit_on_failure off): the
    // bridges may start in any order, and a link that drops is retried.
    set("connect/timeout_ms", "-1".into())?;
    set("connect/exit_on_failure", "false".into())?;
    set(
        "connect/retry",
        r#"{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2 }"#.into(),
    )?;
    let path = |p: &PathBuf| json(p.to_string_lossy().into_owned().into());
    if let Some(ca) = &args.tls_ca {
        set("transport/link/tls/root_ca_certificate", path(ca))?;
    }
    if let (Some(cert), Some(key)) = (&args.tls_cert, &args.tls_key) {
        set("transport/link/tls/listen_certificate", path(cert))?;
        set("transport/link/tls/listen_private_key", path(key))?;
        if args.mtls {
            set("transport/link/tls/connect_certificate", path(cert))?;
            set("transport/link/tls/connect_private_key", path(key))?;
        }
    }
    if args.mtls || !file {
        set("transport/link/tls/enable_mtls", args.mtls.to_string())?;
    }
    Ok(c)
}

/// The local ports of one service: a subscriber for what local peers
/// publish, a publisher for what arrives from Zenoh.
enum Ports {
    Field(BlockSubscriber, BlockPublisher),
    Segments(SegmentSubscriber, SegmentPublisher),
    Control(ControlSubscriber, ControlPublisher),
    Status(StatusSubscriber, StatusPublisher),
    Heartbeat(HeartbeatSubscriber, HeartbeatPublisher),
}

impl Ports {
    fn open(ep: &Endpoint, s: Service, stuck: &StuckPeers) -> Result<Self> {
        Ok(match s {
            Service::Field => Ports::Field(ep.block_subscriber()?, ep.block_publisher(4096)?),
            Service::Segments => {
                Ports::Segments(ep.segment_subscriber()?, ep.segment_publisher(stuck)?)
            }
            Service::Control => Ports::Control(ep.control_subscriber()?, ep.control_publisher()?),
            Service::Status => Ports::Status(ep.status_subscriber()?, ep.status_publisher()?),
            Service::Heartbeat => {
                Ports::Heartbeat(ep.heartbeat_subscriber()?, ep.heartbeat_publisher()?)
            }
        })
    }

    /// The wire bytes of every message local peers published since the
    /// last call (this bridge's own are skipped), oldest first.
    fn drain(&self, out: &mut Vec<Vec<u8>>) -> Result<()> {
        macro_rules! drain {
            ($sub:expr, $publ:expr, |$s:ident| $enc:expr) => {{
                let own = $publ.id();
                while let Some($s) = $sub.receive().map_err(|e| anyhow!("receiving: {e:?}"))? {
                    if $s.header().publisher_id() != own {
                        out.push($enc);
                    }
                }
            }};
        }
        match self {
            Ports::Field(sub, p) => {
                drain!(sub, p, |s| codec::encode_block(
                    s.user_header(),
                    s.payload()
                ))
            }
            Ports::Segments(sub, p) => {
                drain!(sub, p, |s| codec::encode_segment(
                    s.user_header(),
                    s.payload()
                ))
            }
            Ports::Control(sub, p) => drain!(sub, p, |s| codec::encode_control(s.payload())),
            Ports::Status(sub, p) => drain!(sub, p, |s| codec::encode_status(s.payload())),
            Ports::Heartbeat(sub, p) => drain!(sub, p, |s| codec::encode_heartbeat(s.payload())),
        }
        Ok(())
    }

    /// Publishes locally the message `bytes` that arrived from Zenoh.
    fn publish(&self, bytes: &[u8]) -> Result<()> {
        match self {
            Ports::Field(_, p) => {
                let (h, cells) = codec::decode_block(bytes)?;
                transport::send_slice(p, "field block", h, &cells)?;
            }
            Ports::Segments(_, p) => {
                let (h, points) = codec::decode_segment(bytes)?;
                transport::send_slice(p, "segment", h, &points)?;
            }
            Ports::Control(_, p) => {
                transport::send_copy(p, "control", codec::decode_control(bytes)?)?;
            }
            Ports::Status(_, p) => {
                transport::send_copy(p, "status", codec::decode_status(bytes)?)?;
            }
            Ports::Heartbeat(_, p) => {
                transport::send_copy(p, "heartbeat", codec::decode_heartbeat(bytes)?)?;
            }
        }
        Ok(())
    }
}

/// Counters logged at exit.
#[derive(Default)]
struct Counts {
    out: [u64; 5],
    into: [u64; 5],
    refused: u64,
}

fn bridge(
    args: &BridgeArgs,
    plan: &Plan,
    config: zenoh::Config,
    authenticated: bool,
) -> Result<()> {
    let log = |t: &str| tracing::info!(target: "vdpg bridge", "{t}");
    let prefix = &args.pipeline.prefix;
    let ep = Endpoint::open(prefix, "vdpg-bridge")?;
    // Two bridges on one prefix would both forward every message: each
    // would arrive twice on the other hosts.
    if let Some(pid) = ep.live_peers_named("vdpg-bridge").first() {
        bail!(
            "another vdpg bridge (pid {pid}) is bridging prefix {prefix:?}: one bridge per \
             prefix (it carries every service), or use another --prefix"
        );
    }
    // Listeners of the local peers wake on these after a publish.
    let daemon: Notifier = ep.daemon_notifier()?;
    let clients: Notifier = ep.client_notifier()?;
    let stuck = StuckPeers::default();
    let mut ports = Vec::new();
    for (s, _) in &plan.services {
        ports.push(Ports::open(&ep, *s, &stuck)?);
    }
    let session = zenoh::open(config)
        .wait()
        .map_err(|e| anyhow!("cannot open the Zenoh session: {e}"))?;
    let (tx, rx) = mpsc::channel::<(usize, Vec<u8>)>();
    let mut publishers = Vec::new();
    let mut subscribers = Vec::new();
    for (k, (_, key)) in plan.services.iter().enumerate() {
        publishers.push(
            session
                .declare_publisher(key.clone())
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .wait()
                .map_err(|e| anyhow!("Zenoh publisher {key}: {e}"))?,
        );
        let tx = tx.clone();
        subscribers.push(
            session
                .declare_subscriber(key.clone())
                .allowed_origin(zenoh::sample::Locality::Remote)
                .callback(move |sample| {
                    let _ = tx.send((k, sample.payload().to_bytes().into_owned()));
                })
                .wait()
                .map_err(|e| anyhow!("Zenoh subscriber {key}: {e}"))?,
        );
    }
    let names: Vec<&str> = plan.services.iter().map(|(s, _)| s.key()).collect();
    log(&format!(
        "bridging prefix {prefix:?} with Zenoh {}/{{{}}} ({} mode, listen {:?}, connect {:?}, \
         multicast scouting {})",
        args.key,
        names.join(","),
        match (args.mode, &args.zenoh_config) {
            (Some(m), _) => mode_name(m),
            (None, None) => "peer",
            (None, Some(_)) => "the configuration's",
        },
        args.listen,
        args.connect,
        if args.scout { "on" } else { "off" }
    ));
    if !authenticated {
        tracing::warn!(
            target: "vdpg bridge",
            "the link is not authenticated or encrypted (not every endpoint is tls/): anyone \
             who can reach it can read the plan and publish field blocks; see docs/distributed.md"
        );
    }
    let heartbeat = plan
        .services
        .iter()
        .position(|(s, _)| *s == Service::Heartbeat);
    let mut counts = Counts::default();
    let mut outgoing = Vec::new();
    let started = Instant::now();
    while !ep.termination_requested() {
        // Local → Zenoh. A heartbeat counts segments queued before it: it
        // is read first and forwarded after the other services' messages,
        // so it never overtakes a segment it counts.
        let mut held = Vec::new();
        if let Some(h) = heartbeat {
            ports[h].drain(&mut held)?;
        }
        for (k, p) in ports.iter().enumerate() {
            if Some(k) == heartbeat {
                continue;
            }
            outgoing.clear();
            p.drain(&mut outgoing)?;
            for m in &outgoing {
                put(
                    &publishers[k],
                    m,
                    &mut counts.out[plan.services[k].0 as usize],
                )?;
            }
        }
        if let Some(h) = heartbeat {
            for m in &held {
                put(
                    &publishers[h],
                    m,
                    &mut counts.out[Service::Heartbeat as usize],
                )?;
            }
        }
        // Zenoh → local, then wake the local peers.
        let mut any = false;
        let first = rx.recv_timeout(Duration::from_millis(1));
        for (k, bytes) in first.into_iter().chain(rx.try_iter()) {
            let service = plan.services[k].0;
            match ports[k].publish(&bytes) {
                Ok(()) => {
                    counts.into[service as usize] += 1;
                    any = true;
                }
                Err(e) => {
                    counts.refused += 1;
                    tracing::warn!(
                        target: "vdpg bridge",
                        "a {} message from Zenoh ({} bytes) not published: {e:#}",
                        service.key(),
                        bytes.len()
                    );
                }
            }
            // This bridge's own sample must leave its subscriber's buffer
            // before the next publish can block on it.
            outgoing.clear();
            ports[k].drain(&mut outgoing)?;
            for m in &outgoing {
                put(&publishers[k], m, &mut counts.out[service as usize])?;
            }
        }
        if any {
            transport::notify(&daemon);
            transport::notify(&clients);
        }
    }
    let list = |c: &[u64; 5]| -> String {
        Service::ALL
            .iter()
            .map(|s| format!("{} {}", s.key(), c[*s as usize]))
            .collect::<Vec<_>>()
            .join(", ")
    };
    log(&format!(
        "stopping after {:.1} s: to Zenoh {}; from Zenoh {}; refused {}",
        started.elapsed().as_secs_f64(),
        list(&counts.out),
        list(&counts.into),
        counts.refused
    ));
    drop(subscribers);
    drop(publishers);
    let _ = session.close().wait();
    Ok(())
}

/// Zenoh's name of the mode.
fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Peer => "peer",
        Mode::Client => "client",
    }
}

/// Puts `bytes` on Zenoh (blocking while the link is congested).
fn put(p: &zenoh::pubsub::Publisher<'_>, bytes: &[u8], count: &mut u64) -> Result<()> {
    p.put(bytes.to_vec())
        .wait()
        .map_err(|e| anyhow!("Zenoh put on {}: {e}", p.key_expr()))?;
    *count += 1;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        b: BridgeArgs,
    }

    /// Whether the configuration of `args` is TLS only (no warning).
    fn tls(args: &[&str]) -> bool {
        let cli = Cli::try_parse_from(std::iter::once("t").chain(args.iter().copied())).unwrap();
        all_tls(&zenoh_config(&cli.b).unwrap())
    }

    fn plan(args: &[&str]) -> Result<Plan> {
        let cli = Cli::try_parse_from(std::iter::once("t").chain(args.iter().copied()))?;
        Plan::of(&cli.b)
    }

    #[test]
    fn services_keys_and_the_allow_list() {
        let p = plan(&["--key", "lab/cell7"]).unwrap();
        let keys: Vec<&str> = p.services.iter().map(|(_, k)| k.as_str()).collect();
        assert_eq!(
            keys,
            [
                "lab/cell7/field",
                "lab/cell7/segments",
                "lab/cell7/control",
                "lab/cell7/status",
                "lab/cell7/heartbeat"
            ]
        );
        assert!(
            !tls(&["--key", "lab/cell7"]),
            "no endpoint at all is not authenticated"
        );
        let p = plan(&[
            "--services",
            "segments,heartbeat",
            "--allow",
            "vdpg/pipeline/segments",
        ])
        .unwrap();
        assert_eq!(p.services.len(), 1);
        assert_eq!(p.services[0].0, Service::Segments);
        let p = plan(&["--allow", "vdpg/pipeline/*"]).unwrap();
        assert_eq!(p.services.len(), 5);
        let e = plan(&["--allow", "other/**"]).unwrap_err();
        assert!(format!("{e:#}").contains("no service left"), "{e:#}");
    }

    /// config/zenoh-bridge.json5 is a configuration Zenoh reads; the flags
    /// given override its keys, the others stay.
    #[test]
    fn the_example_configuration_reads_and_flags_override_it() {
        let file = concat!(env!("CARGO_MANIFEST_DIR"), "/config/zenoh-bridge.json5");
        let cli =
            Cli::try_parse_from(["t", "--zenoh-config", file, "--connect", "tls/h:1"]).unwrap();
        let c = zenoh_config(&cli.b).unwrap();
        let get = |k: &str| c.get_json(k).unwrap();
        assert_eq!(get("mode"), "\"peer\"");
        assert_eq!(get("connect/endpoints"), "[\"tls/h:1\"]");
        assert_eq!(get("listen/endpoints"), "[\"tls/0.0.0.0:7447\"]");
        assert_eq!(get("scouting/multicast/enabled"), "false");
        assert_eq!(get("transport/link/tls/enable_mtls"), "true");
        assert_eq!(get("access_control/enabled"), "true");
        assert_eq!(get("connect/exit_on_failure"), "false");
    }

    #[test]
    fn bad_flags_are_refused_with_the_reason() {
        for (args, says) in [
            (&["--key", "a/*"][..], "without wildcards"),
            (&["--key", "a//b"][..], "not a key expression"),
            (&["--allow", "a//b"][..], "--allow"),
            (&["--connect", "tls/h:1"][..], "needs --tls-ca"),
            (
                &["--listen", "tls/h:1", "--tls-ca", "/etc/hostname"][..],
                "--tls-cert and --tls-key",
            ),
            (&["--mtls", "--tls-ca", "/etc/hostname"][..], "--mtls needs"),
            (
                &["--tls-ca", "/nonexistent/ca.pem"][..],
                "cannot read --tls-ca",
            ),
        ] {
            let e = plan(args)
                .err()
                .unwrap_or_else(|| panic!("{args:?} accepted"));
            assert!(format!("{e:#}").contains(says), "{args:?}: {e:#}");
        }
        assert!(
            plan(&["--services", "blocks"]).is_err(),
            "an unknown service"
        );
        assert!(tls(&["--connect", "tls/h:1", "--tls-ca", "/etc/hostname"]));
        assert!(
            !tls(&[
                "--connect",
                "tls/h:1",
                "--listen",
                "tcp/h:2",
                "--tls-ca",
                "/etc/hostname"
            ]),
            "one plain endpoint"
        );
        // The example file listens on tls/ only: no warning.
        let file = concat!(env!("CARGO_MANIFEST_DIR"), "/config/zenoh-bridge.json5");
        assert!(tls(&["--zenoh-config", file]));
        assert!(!tls(&["--zenoh-config", file, "--connect", "tcp/h:1"]));
    }
}
