use super::virtual_printer::{Fault, Reply, VirtualPrinter, VirtualPrinterOptions};
use super::*;
use std::collections::{BTreeMap, VecDeque};

#[test]
fn frames_and_checksums_match_known_lines() {
    // The handshake line every RepRap host sends.
    assert_eq!(frame(0, "M110 N0"), "N0 M110 N0*125");
    assert_eq!(checksum(""), 0);
    assert_eq!(checksum("N1 G28"), b'N' ^ b'1' ^ b' ' ^ b'G' ^ b'2' ^ b'8');
}

#[test]
fn prepare_strips_comments_and_refuses_what_cannot_be_framed() {
    let t = "; header\nG28 ; home\n\n   \nG1 X1 Y2   ;move\nM104 S200\n";
    assert_eq!(prepare(t).unwrap(), ["G28", "G1 X1 Y2", "M104 S200"]);
    let e = prepare("G28\nG1 X1*5\n").unwrap_err();
    assert!(e.to_string().contains("line 2"), "{e}");
    assert!(prepare("N5 G28\n")
        .unwrap_err()
        .to_string()
        .contains("line number"));
    assert!(prepare("G1 X1\u{e9}\n").is_err());
    // `N` as a command word that is not a line number is fine.
    assert!(prepare("M117 Nozzle\n").is_ok());
}

#[test]
fn responses_are_classified() {
    assert_eq!(parse_response("ok"), Response::Ok);
    assert_eq!(parse_response("ok T:20.0 /0.0"), Response::Ok);
    assert_eq!(parse_response("ok N10 P15 B3"), Response::Ok);
    assert_eq!(parse_response("Resend: 12"), Response::Resend(12));
    assert_eq!(parse_response("Resend:N12"), Response::Resend(12));
    assert_eq!(parse_response("rs N7"), Response::Resend(7));
    assert_eq!(parse_response("rs 7"), Response::Resend(7));
    assert!(matches!(
        parse_response("Resend: x"),
        Response::Malformed(_)
    ));
    assert_eq!(parse_response("echo:busy: processing"), Response::Busy);
    assert_eq!(parse_response("busy: paused for user"), Response::Busy);
    assert_eq!(parse_response("wait"), Response::Wait);
    assert_eq!(parse_response("start"), Response::Start);
    assert!(matches!(
        parse_response(" T:150.2 /210.0 B:60.0 /60.0 @:127 W:?"),
        Response::Temperature(_)
    ));
    let e = parse_response("Error:checksum mismatch, Last Line: 4");
    assert_eq!(e, Response::Error("checksum mismatch, Last Line: 4"));
    assert!(!e.is_fatal());
    assert!(parse_response("Error:Printer halted. kill() called!").is_fatal());
    assert!(parse_response("!! Thermal runaway").is_fatal());
    assert_eq!(
        parse_response("echo:SD card ok"),
        Response::Other("echo:SD card ok")
    );
}

/// Runs a session against the firmware model in one thread: the printer
/// takes each line as it is written; silence (nothing to send, nothing to
/// read, lines in flight) is reported to the session.
fn run(program: &[String], window: usize, opts: VirtualPrinterOptions) -> (VirtualPrinter, Stats) {
    let mut s = Session::new(program.to_vec(), SessionOptions { window }).unwrap();
    let mut p = VirtualPrinter::new(opts);
    let mut wire: VecDeque<String> = VecDeque::new();
    let mut replies: VecDeque<String> = VecDeque::new();
    for _ in 0..1_000_000 {
        if s.is_done() {
            return (p, s.stats());
        }
        while let Some(l) = s.poll() {
            wire.push_back(l);
        }
        // The printer reads one line, then the host reads what came back.
        if let Some(l) = wire.pop_front() {
            for r in p.receive(&l) {
                if let Reply::Say(t) = r {
                    replies.push_back(t);
                }
            }
        }
        if let Some(r) = replies.pop_front() {
            s.on_line(&r).unwrap();
        } else if wire.is_empty() && s.awaiting() {
            s.on_silence();
        }
    }
    panic!("session did not finish");
}

fn program(n: usize) -> Vec<String> {
    (0..n).map(|i| format!("G1 X{i} Y{}", i % 7)).collect()
}

/// Asserts that the printer executed `prog` exactly: the handshake first,
/// then every line once, in order, then the closing probe; shows the first
/// difference only.
fn assert_executed(p: &VirtualPrinter, prog: &[String], ctx: &str) {
    let ex = p.executed();
    assert_eq!(ex.first().map(String::as_str), Some("M110 N0"), "{ctx}");
    assert_eq!(ex.last().map(String::as_str), Some("M105"), "{ctx}");
    let body = &ex[1..ex.len() - 1];
    let body: Vec<&String> = body.iter().filter(|c| *c != "M105").collect();
    if let Some(i) = (0..body.len().max(prog.len())).find(|&i| body.get(i).copied() != prog.get(i))
    {
        panic!(
            "{ctx}: executed line {i} is {:?}, the program's is {:?} ({} executed, {} in the program)",
            body.get(i),
            prog.get(i),
            body.len(),
            prog.len()
        );
    }
}

#[test]
fn clean_run_executes_every_line_once_in_order() {
    let prog = program(200);
    for window in [1, 2, 4, 8] {
        let (p, st) = run(&prog, window, VirtualPrinterOptions::default());
        assert_executed(&p, &prog, &format!("window {window}"));
        assert_eq!(st.resends, 0);
        assert_eq!(st.write_offs, 0);
    }
}

#[test]
fn each_fault_is_recovered_at_every_window() {
    let prog = program(60);
    for fault in Fault::ALL {
        for window in [1, 3, 8] {
            let mut faults = BTreeMap::new();
            // Early, middle, and the very last line.
            for n in [1, 30, 60] {
                faults.insert(n, fault);
            }
            let (p, st) = run(
                &prog,
                window,
                VirtualPrinterOptions {
                    faults_at: faults,
                    ..Default::default()
                },
            );
            assert_executed(&p, &prog, &format!("{fault:?} window {window}"));
            let injected: u64 = p.injected().values().sum();
            assert_eq!(injected, 3, "{fault:?} window {window}");
            match fault {
                Fault::Checksum | Fault::LineNumber | Fault::Resend => {
                    assert_eq!(st.resends, 3, "{fault:?} window {window}")
                }
                Fault::DropOk => assert!(st.write_offs >= 3),
                Fault::Busy => assert_eq!(st.busy, 9),
            }
        }
    }
}

#[test]
fn random_faults_with_a_fixed_seed() {
    let prog = program(500);
    for (window, seed) in [(1, 11), (4, 12), (8, 13)] {
        let (p, st) = run(
            &prog,
            window,
            VirtualPrinterOptions {
                random_rate: 0.1,
                seed,
                ..Default::default()
            },
        );
        assert_executed(&p, &prog, &format!("window {window} seed {seed}"));
        assert!(st.resends > 10, "{st:?}");
    }
}

#[test]
fn a_temperature_wait_is_sent_alone() {
    let prog: Vec<String> = ["M104 S200", "M109 S200", "G28", "G1 X1"]
        .map(String::from)
        .to_vec();
    let mut s = Session::new(prog, SessionOptions { window: 8 }).unwrap();
    s.poll();
    s.on_line("ok").unwrap();
    let sent: Vec<String> = std::iter::from_fn(|| s.poll()).collect();
    assert_eq!(sent.len(), 2, "{sent:?}");
    assert!(sent[1].contains("M109"));
    assert_eq!(
        s.on_line("T:100.0 /200.0 B:20.0 /0.0 W:?").unwrap(),
        Event::Temperature("T:100.0 /200.0 B:20.0 /0.0 W:?".into())
    );
    assert_eq!(s.poll(), None);
    s.on_line("ok").unwrap();
    assert_eq!(s.poll(), None, "the M109 is still in flight");
    s.on_line("ok").unwrap();
    assert!(s.poll().unwrap().contains("G28"));
}

#[test]
fn pause_stops_new_lines_and_cancel_sends_the_stop_sequence() {
    let mut s = Session::new(program(10), SessionOptions { window: 2 }).unwrap();
    s.poll();
    s.on_line("ok").unwrap();
    assert!(s.poll().is_some());
    s.pause();
    assert!(s.poll().is_none(), "paused");
    s.on_line("ok").unwrap();
    assert!(s.poll().is_none(), "still paused");
    assert!(!s.awaiting());
    s.resume();
    assert!(s.poll().unwrap().starts_with("N2 "));
    let dropped = s.cancel(vec!["M104 S0".into(), "M84".into()]);
    assert_eq!(dropped, 8);
    assert!(s.is_cancelling());
    assert!(s.poll().unwrap().starts_with("N3 M104 S0*"));
    s.on_line("ok").unwrap();
    s.on_line("ok").unwrap();
    assert!(s.poll().unwrap().starts_with("N4 M84*"));
    s.on_line("ok").unwrap();
    assert!(!s.is_done(), "not before the closing probe");
    assert_eq!(s.poll().as_deref(), Some("N5 M105*34"));
    s.on_line("Resend: 5").unwrap();
    s.on_line("ok").unwrap();
    assert!(!s.is_done(), "the probe was refused");
    assert_eq!(s.poll().as_deref(), Some("N5 M105*34"));
    s.on_line("ok T:20.0 /0.0 B:20.0 /0.0").unwrap();
    assert!(s.is_done());
    assert_eq!(s.progress(), (2, 10));
}

#[test]
fn cancel_during_a_temperature_wait_interrupts_it() {
    let mut s = Session::new(vec!["M109 S200".into(), "G28".into()], Default::default()).unwrap();
    s.poll();
    s.on_line("ok").unwrap();
    assert!(s.poll().unwrap().contains("M109"));
    s.cancel(vec!["M104 S0".into()]);
    assert_eq!(s.poll().as_deref(), Some("M108"));
}

#[test]
fn protocol_violations_are_errors() {
    let mut s = Session::new(program(3), Default::default()).unwrap();
    assert_eq!(
        Session::new(vec![], SessionOptions { window: 0 }).unwrap_err(),
        SessionError::ZeroWindow
    );
    s.poll();
    s.on_line("ok").unwrap();
    s.poll();
    assert!(matches!(
        s.on_line("Resend: 9"),
        Err(SessionError::ResendBeyondSent { asked: 9, .. })
    ));
    assert!(matches!(
        s.on_line("start"),
        Err(SessionError::PrinterReset { line: 1, total: 3 })
    ));
    assert!(matches!(
        s.on_line("Error:Printer halted. kill() called!"),
        Err(SessionError::PrinterHalted(_))
    ));
}
