//! `vdpg demo`: the whole shared-memory pipeline on the built-in MBB beam,
//! as three separate processes of this executable — a producer
//! (`vdpg publish`), the daemon (`vdpg serve`) and a streamer
//! (`vdpg stream`) — under a prefix of their own. It writes the field, the
//! streamed G-code and a preview SVG to the output directory, stops the
//! daemon with SIGTERM and checks that no shared memory is left.
//!
//! The producer is built in one place, [`producer`]: today it writes the
//! MBB case's field to a file and publishes it; a topology optimiser that
//! writes numbered field files (`vdpg publish --field 'dir/f-{:04}.json'`)
//! or links `vdpg-ipc` itself replaces that function alone. The built-in
//! optimiser (`vdpg optimize --publish -o out/field.json`) would fit there
//! too, with the streamer waiting for the final generation instead of
//! `--once` (it publishes several).

use crate::exit::{Code, Failure, EXIT_FAILURE, EXIT_INPUT, EXIT_OUTPUT};
use crate::files::{check_road, load_config, load_config_for, write_atomic, Printer};
use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use vdpg::gcode::emit;
use vdpg::{cases, io, preview, PlanParams};

/// Flags of `vdpg demo`.
#[derive(Args)]
pub(crate) struct DemoArgs {
    /// Output directory: field.json, mbb.gcode, preview.svg and the
    /// processes' logs (logs/).
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Service prefix of the demo's pipeline (default: `demo` and this
    /// process's id, so demos never meet each other or a running daemon).
    #[arg(long)]
    prefix: Option<String>,
    /// Printer profile of the G-code (see `vdpg printers`). Given, its
    /// nozzle also sets the road, as for `vdpg plan --printer`; the demo
    /// passes it to both the daemon and the streamer. Default:
    /// generic-175-08 with Table 1's road.
    #[arg(long, value_name = "PROFILE")]
    printer: Option<String>,
    /// Seconds to wait for each stage before giving up.
    #[arg(long, default_value_t = 120.0)]
    timeout: f64,
}

pub(crate) fn run(args: DemoArgs) -> std::result::Result<(), Failure> {
    // Inputs are checked before any process starts.
    let printer = Printer::of(args.printer.as_deref()).code(EXIT_INPUT)?;
    let (_, params, road) = load_config_for(None, &[], &printer).code(EXIT_INPUT)?;
    if let Some(line) = road.describe(&params) {
        eprintln!("{line}");
    }
    check_road(&params, params.layer_height(), &printer.profile).code(EXIT_INPUT)?;
    let prefix = args
        .prefix
        .clone()
        .unwrap_or_else(|| format!("demo{}", std::process::id()));
    vdpg_ipc::transport::ServiceNames::new(&prefix)
        .map_err(anyhow::Error::new)
        .code(EXIT_INPUT)?;
    std::fs::create_dir_all(args.out.join("logs"))
        .with_context(|| format!("cannot create {}", args.out.display()))
        .code(EXIT_OUTPUT)?;
    demo(&args, &prefix, &params).code(EXIT_FAILURE)
}

/// The producer: writes its input under `out` and returns the command that
/// publishes it (arguments after the executable, without `--prefix`). The
/// one place to change when the field comes from an optimiser.
fn producer(out: &Path) -> Result<(Vec<String>, PathBuf)> {
    let field = out.join("field.json");
    write_atomic(&field, wire_exact_mbb()?.as_bytes())?;
    let args = vec![
        "publish".to_owned(),
        "--field".to_owned(),
        field.display().to_string(),
        "--final".to_owned(),
    ];
    Ok((args, field))
}

/// The MBB field in the JSON interchange format with every value rounded to
/// `f32` (what the wire carries) and written exactly, so that
/// `vdpg plan --field out/field.json -o …` writes the same G-code as the
/// pipeline.
fn wire_exact_mbb() -> Result<String> {
    let (_, params) = load_config(None, &[])?;
    let f = cases::mbb(params.solid_threshold()).context("built-in MBB case")?;
    Ok(crate::files::wire_exact_json(&f))
}

/// The demo's children: on drop (an error or SIGINT/SIGTERM) each gets
/// SIGTERM and a moment to shut down cleanly, then SIGKILL; the prefix's
/// shared-memory files are removed with them.
struct Children {
    prefix: String,
    logs: PathBuf,
    running: Vec<(&'static str, Child)>,
}

impl Children {
    fn spawn(&mut self, name: &'static str, args: &[String]) -> Result<u32> {
        let exe = std::env::current_exe().context("locating the vdpg executable")?;
        let log = |ext: &str| -> Result<std::fs::File> {
            let p = self.logs.join(format!("{name}.{ext}"));
            std::fs::File::create(&p).with_context(|| format!("cannot create {}", p.display()))
        };
        let child = Command::new(&exe)
            .args(args)
            .args(["--prefix", &self.prefix])
            .stdin(Stdio::null())
            .stdout(log("out")?)
            .stderr(log("err")?)
            .spawn()
            .with_context(|| format!("cannot start {} {name}", exe.display()))?;
        let pid = child.id();
        self.running.push((name, child));
        Ok(pid)
    }

    /// The last lines of a child's stderr, for an error message.
    fn tail(&self, name: &str) -> String {
        let text =
            std::fs::read_to_string(self.logs.join(format!("{name}.err"))).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        let from = lines.len().saturating_sub(8);
        lines[from..].join("\n")
    }

    /// Waits up to `limit` for `name` to exit successfully, failing early
    /// when any other child dies or SIGINT/SIGTERM arrives.
    fn wait(&mut self, name: &str, limit: Duration) -> Result<()> {
        let started = Instant::now();
        loop {
            if vdpg_ipc::transport::termination_requested() {
                bail!("interrupted: stopping the pipeline");
            }
            for (n, c) in &mut self.running {
                if let Some(status) = c.try_wait().context("waiting for a child")? {
                    let n = *n;
                    if n == name && status.success() {
                        self.running.retain(|(m, _)| *m != name);
                        return Ok(());
                    }
                    let tail = self.tail(n);
                    bail!(
                        "{n} exited with {status} (log: {})\n{tail}",
                        self.logs.join(format!("{n}.err")).display()
                    );
                }
            }
            if started.elapsed() > limit {
                bail!(
                    "{name} did not finish within {limit:?} (log: {})\n{}",
                    self.logs.join(format!("{name}.err")).display(),
                    self.tail(name)
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// SIGTERM to `name`, then waits for a clean exit.
    fn terminate(&mut self, name: &str, limit: Duration) -> Result<()> {
        let pid = self
            .running
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, c)| c.id())
            .ok_or_else(|| anyhow!("{name} is not running"))?;
        sigterm(pid)?;
        self.wait(name, limit)
    }
}

/// Sends SIGTERM. std has no signal API and the planner forbids unsafe
/// code: the system's kill(1) sends it.
fn sigterm(pid: u32) -> Result<()> {
    let sent = Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .stderr(Stdio::null())
        .status()
        .context("running kill -TERM")?;
    if !sent.success() {
        bail!("kill -TERM {pid} failed ({sent})");
    }
    Ok(())
}

impl Drop for Children {
    fn drop(&mut self) {
        if self.running.is_empty() {
            return;
        }
        for (_, c) in &mut self.running {
            let _ = sigterm(c.id());
        }
        let started = Instant::now();
        while started.elapsed() < Duration::from_secs(5)
            && self
                .running
                .iter_mut()
                .any(|(_, c)| c.try_wait().ok().flatten().is_none())
        {
            std::thread::sleep(Duration::from_millis(20));
        }
        for (_, c) in &mut self.running {
            let _ = c.kill();
            let _ = c.wait();
        }
        for f in vdpg_ipc::transport::files_of_prefix(&self.prefix) {
            let _ = std::fs::remove_file(f);
        }
    }
}

fn demo(args: &DemoArgs, prefix: &str, params: &PlanParams) -> Result<()> {
    // From here on SIGINT/SIGTERM no longer end the demo at once: it
    // stops its processes cleanly first (see `Children`).
    let _ = vdpg_ipc::transport::termination_requested();
    let limit = Duration::from_secs_f64(args.timeout.clamp(1.0, 1e6));
    let started = Instant::now();
    let step = |n: u32, text: &str| {
        println!("[{n}/6 {:5.1} s] {text}", started.elapsed().as_secs_f64());
    };
    let leftovers = vdpg_ipc::transport::files_of_prefix(prefix);
    if !leftovers.is_empty() {
        bail!(
            "prefix {prefix:?} is in use or was not cleaned up ({} files, e.g. {}); choose another --prefix",
            leftovers.len(),
            leftovers[0].display()
        );
    }
    let out = &args.out;
    let gcode = out.join("mbb.gcode");
    let svg = out.join("preview.svg");
    let _ = std::fs::remove_file(&gcode);
    let timeout = format!("{}", limit.as_secs_f64());
    let mut kids = Children {
        prefix: prefix.to_owned(),
        logs: out.join("logs"),
        running: Vec::new(),
    };

    // The daemon and the streamer get the same printer, so plan and
    // G-code use the same road.
    let printer: Vec<String> = match &args.printer {
        Some(spec) => vec!["--printer".into(), spec.clone()],
        None => Vec::new(),
    };
    let mut serve = vec!["serve".to_owned(), "-q".to_owned()];
    serve.extend(printer.iter().cloned());
    let pid = kids.spawn("serve", &serve)?;
    step(
        1,
        &format!("daemon started (vdpg serve, pid {pid}, prefix {prefix:?})"),
    );
    let mut stream = vec![
        "stream".to_owned(),
        "-o".to_owned(),
        gcode.display().to_string(),
        "--once".to_owned(),
        "--timeout".to_owned(),
        timeout.clone(),
    ];
    stream.extend(printer);
    let pid = kids.spawn("stream", &stream)?;
    step(2, &format!("streamer started (vdpg stream, pid {pid})"));
    let (mut publish, field) = producer(out)?;
    publish.extend(["--timeout".into(), timeout]);
    let pid = kids.spawn("publish", &publish)?;
    step(
        3,
        &format!(
            "producer started (vdpg publish of {}, pid {pid}); the daemon plans when the field is complete",
            field.display()
        ),
    );
    kids.wait("publish", limit)?;
    let said = std::fs::read_to_string(kids.logs.join("publish.out")).unwrap_or_default();
    step(4, said.trim());
    kids.wait("stream", limit)?;
    let text = std::fs::read_to_string(&gcode)
        .with_context(|| format!("the streamer wrote no {}", gcode.display()))?;
    let status = std::fs::read_to_string(kids.logs.join("stream.err")).unwrap_or_default();
    // The streamer's last log line, without its timestamp, level and target.
    let last = status.lines().last().unwrap_or("");
    let paths_line = last
        .split_once("vdpg stream: ")
        .map_or(last, |(_, message)| message);
    step(
        5,
        &format!(
            "G-code received: {} lines ({paths_line})",
            text.lines().count()
        ),
    );

    // The preview from the streamed G-code (the planner's own SVG code).
    let field_text = std::fs::read_to_string(&field)?;
    let f = io::field_from_json(&field_text, params.solid_threshold())
        .context("reading back the demo field")?;
    let mut paths = vdpg::gcode::read_toolpath(&text)
        .context("reading back the streamed G-code")?
        .paths;
    if let Some(pl) = emit::read_placement(&text) {
        for p in &mut paths {
            for q in p.iter_mut() {
                *q = pl.undo(*q);
            }
        }
    }
    let opts = preview::PreviewOptions {
        title: Some(format!(
            "vdpg demo (MBB via the pipeline) - {} paths",
            paths.len()
        )),
        road_width: params.d_sep(),
        layer_height: vdpg::layers::lattice(&f, params).map_or(params.layer_height(), |l| l.height),
        ..Default::default()
    };
    write_atomic(&svg, preview::svg(&f, &paths, &opts).as_bytes())?;

    kids.terminate("serve", Duration::from_secs(10))?;
    let left: Vec<PathBuf> = vdpg_ipc::transport::files_of_prefix(prefix)
        .into_iter()
        .filter(|p| !p.to_string_lossy().ends_with(".global_mgmt"))
        .collect();
    // The node counter iceoryx2 keeps per prefix belongs to no process;
    // the demo's prefix is its own, so it goes too.
    for f in vdpg_ipc::transport::files_of_prefix(prefix) {
        let _ = std::fs::remove_file(f);
    }
    if !left.is_empty() {
        bail!(
            "the daemon left {} shared-memory file(s) behind, e.g. {}",
            left.len(),
            left[0].display()
        );
    }
    step(
        6,
        "daemon stopped with SIGTERM; no shared-memory files left",
    );
    println!(
        "wrote {} (G-code), {} (preview), {} (field); logs in {}",
        gcode.display(),
        svg.display(),
        field.display(),
        kids.logs.display()
    );
    Ok(())
}
