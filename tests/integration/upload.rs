//! The upload sinks (`vdpg send --to octoprint:` / `moonraker:`) against a
//! small fake HTTP server in the test, on 127.0.0.1: it records one
//! request and answers with a fixed status. This checks what the sink
//! sends (method, path, API key header, multipart form); the real OctoPrint
//! is exercised by `scripts/octoprint-e2e.sh`.

use crate::harness::proc::{text, vdpg_command};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpListener;
use std::sync::mpsc;
use std::time::Duration;

/// One HTTP request as received.
struct Request {
    head: String,
    body: Vec<u8>,
}

/// Serves one request on a fresh loopback port with `status`; returns the
/// base URL and the receiver of the request.
fn fake_host(status: &'static str) -> (String, mpsc::Receiver<Request>) {
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind");
    let url = format!("http://{}", listener.local_addr().unwrap());
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let (stream, _) = listener.accept().expect("accept");
        stream
            .set_read_timeout(Some(Duration::from_secs(30)))
            .unwrap();
        let mut r = BufReader::new(stream);
        let mut head = String::new();
        loop {
            let mut line = String::new();
            if r.read_line(&mut line).unwrap_or(0) == 0 || line == "\r\n" {
                break;
            }
            head += &line;
        }
        let len = head
            .lines()
            .find_map(|l| {
                let (k, v) = l.split_once(':')?;
                k.eq_ignore_ascii_case("content-length")
                    .then(|| v.trim().parse::<usize>().ok())?
            })
            .unwrap_or(0);
        let mut body = vec![0; len];
        r.read_exact(&mut body).expect("body");
        let answer = format!(
            "HTTP/1.1 {status}\r\nContent-Type: application/json\r\nContent-Length: 2\r\nConnection: close\r\n\r\n{{}}"
        );
        let mut s = r.into_inner();
        let _ = s.write_all(answer.as_bytes());
        let _ = tx.send(Request { head, body });
    });
    (url, rx)
}

const GCODE: &str = "; part\nG28\nG1 X1 Y1 F600\n";

fn send(dir: &std::path::Path, args: &[&str], env: &[(&str, &str)]) -> std::process::Output {
    let mut c = vdpg_command();
    c.arg("send").args(args).current_dir(dir);
    c.env_remove("OCTOPRINT_API_KEY")
        .env_remove("MOONRAKER_API_KEY");
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("spawn vdpg send")
}

/// The value of form field `name` in a multipart body.
fn field(body: &str, name: &str) -> Option<String> {
    let key = format!("name=\"{name}\"");
    let at = body.find(&key)?;
    let rest = &body[at..];
    let start = rest.find("\r\n\r\n")? + 4;
    let end = rest[start..].find("\r\n--")?;
    Some(rest[start..start + end].to_owned())
}

#[test]
fn octoprint_upload_posts_the_file_with_the_api_key() {
    let dir = scratch!();
    std::fs::write(dir.join("part.gcode"), GCODE).unwrap();
    std::fs::write(dir.join("key.txt"), "k3y-from-file\n").unwrap();
    let (url, rx) = fake_host("201 Created");
    let to = format!("octoprint:{url}");
    let out = send(
        &dir,
        &[
            "part.gcode",
            "--to",
            &to,
            "--print",
            "--api-key-file",
            "key.txt",
        ],
        &[],
    );
    assert!(out.status.success(), "{}", text(&out));
    let req = rx.recv_timeout(Duration::from_secs(30)).expect("a request");
    assert!(
        req.head.starts_with("POST /api/files/local HTTP/1.1\r\n"),
        "{}",
        req.head
    );
    assert!(
        req.head
            .to_ascii_lowercase()
            .contains("x-api-key: k3y-from-file\r\n"),
        "{}",
        req.head
    );
    let body = String::from_utf8(req.body).unwrap();
    assert_eq!(field(&body, "print").as_deref(), Some("true"));
    assert_eq!(field(&body, "select").as_deref(), Some("true"));
    assert!(body.contains("filename=\"part.gcode\""), "{body}");
    // The file as it is, comments included: the host strips them itself.
    assert_eq!(field(&body, "file").as_deref(), Some(GCODE));
}

#[test]
fn octoprint_needs_a_key_and_reports_a_refusal() {
    let dir = scratch!();
    std::fs::write(dir.join("part.gcode"), GCODE).unwrap();
    let out = send(
        &dir,
        &["part.gcode", "--to", "octoprint:http://127.0.0.1:9"],
        &[],
    );
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(text(&out).contains("OCTOPRINT_API_KEY"), "{}", text(&out));
    let (url, rx) = fake_host("403 Forbidden");
    let to = format!("octoprint:{url}");
    let out = send(
        &dir,
        &["part.gcode", "--to", &to],
        &[("OCTOPRINT_API_KEY", "wrong")],
    );
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(text(&out).contains("403"), "{}", text(&out));
    let req = rx.recv_timeout(Duration::from_secs(30)).expect("a request");
    assert!(req
        .head
        .to_ascii_lowercase()
        .contains("x-api-key: wrong\r\n"));
}

#[test]
fn moonraker_upload_posts_to_the_gcodes_root_and_prints() {
    let dir = scratch!();
    std::fs::write(dir.join("part.gcode"), GCODE).unwrap();
    let (url, rx) = fake_host("201 Created");
    let to = format!("moonraker:{url}");
    let out = send(
        &dir,
        &["part.gcode", "--to", &to, "--print", "--name", "beam.gcode"],
        &[],
    );
    assert!(out.status.success(), "{}", text(&out));
    let req = rx.recv_timeout(Duration::from_secs(30)).expect("a request");
    assert!(
        req.head
            .starts_with("POST /server/files/upload HTTP/1.1\r\n"),
        "{}",
        req.head
    );
    assert!(
        !req.head.to_ascii_lowercase().contains("x-api-key"),
        "no key set"
    );
    let body = String::from_utf8(req.body).unwrap();
    assert_eq!(field(&body, "root").as_deref(), Some("gcodes"));
    assert_eq!(field(&body, "print").as_deref(), Some("true"));
    assert!(body.contains("filename=\"beam.gcode\""), "{body}");
    assert_eq!(field(&body, "file").as_deref(), Some(GCODE));
}
