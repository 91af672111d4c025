//! The upload sinks: OctoPrint (`POST /api/files/local`) and Moonraker
//! (`POST /server/files/upload`), one multipart form each, over plain HTTP
//! with `ureq`.

use anyhow::{bail, Context, Result};
use std::path::Path;
use std::time::Duration;

/// Which print host.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Host {
    OctoPrint,
    Moonraker,
}

impl Host {
    fn env_var(self) -> &'static str {
        match self {
            Host::OctoPrint => "OCTOPRINT_API_KEY",
            Host::Moonraker => "MOONRAKER_API_KEY",
        }
    }
}

/// The API key: the first line of `file`, else the environment variable;
/// required for OctoPrint, optional for Moonraker (which may trust the
/// local network).
pub(super) fn api_key(host: Host, file: Option<&Path>) -> Result<Option<String>> {
    let key = match file {
        Some(p) => Some(
            std::fs::read_to_string(p)
                .with_context(|| format!("reading the API key file {}", p.display()))?
                .lines()
                .next()
                .unwrap_or("")
                .trim()
                .to_owned(),
        ),
        None => std::env::var(host.env_var())
            .ok()
            .map(|k| k.trim().to_owned()),
    }
    .filter(|k| !k.is_empty());
    if key.is_none() && host == Host::OctoPrint {
        bail!(
            "OctoPrint needs an API key: set {} or pass --api-key-file",
            host.env_var()
        );
    }
    Ok(key)
}

/// A multipart/form-data body: text fields, then the file.
fn multipart(fields: &[(&str, &str)], name: &str, file: &[u8]) -> (String, Vec<u8>) {
    // A boundary that does not occur in the file.
    let mut salt = vdpg_ipc::transport::fresh_nonce();
    let boundary = loop {
        let b = format!("----vdpg-{salt:016x}");
        if !file.windows(b.len()).any(|w| w == b.as_bytes()) {
            break b;
        }
        salt = salt.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
    };
    let mut body = Vec::with_capacity(file.len() + 512);
    for (k, v) in fields {
        body.extend_from_slice(
            format!("--{boundary}\r\nContent-Disposition: form-data; name=\"{k}\"\r\n\r\n{v}\r\n")
                .as_bytes(),
        );
    }
    body.extend_from_slice(
        format!(
            "--{boundary}\r\nContent-Disposition: form-data; name=\"file\"; filename=\"{name}\"\r\nContent-Type: application/octet-stream\r\n\r\n"
        )
        .as_bytes(),
    );
    body.extend_from_slice(file);
    body.extend_from_slice(format!("\r\n--{boundary}--\r\n").as_bytes());
    (format!("multipart/form-data; boundary={boundary}"), body)
}

/// Uploads `file` as `name` to the host at `base` (`http://host:port`);
/// returns a line for the log.
pub(super) fn upload(
    host: Host,
    base: &str,
    name: &str,
    file: &[u8],
    select: bool,
    print: bool,
    key: Option<&str>,
) -> Result<String> {
    if name.is_empty()
        || name.contains(['/', '\\', '"', '\r', '\n'])
        || !name.to_ascii_lowercase().ends_with(".gcode")
    {
        bail!("upload name {name:?}: a plain file name ending in .gcode is needed");
    }
    let flag = |b: bool| if b { "true" } else { "false" };
    let (url, fields): (String, Vec<(&str, &str)>) = match host {
        Host::OctoPrint => (
            format!("{base}/api/files/local"),
            vec![("select", flag(select || print)), ("print", flag(print))],
        ),
        Host::Moonraker => {
            if select {
                bail!("--select is an OctoPrint option (Moonraker starts a file with --print)");
            }
            let mut f = vec![("root", "gcodes")];
            if print {
                f.push(("print", "true"));
            }
            (format!("{base}/server/files/upload"), f)
        }
    };
    let (content_type, body) = multipart(&fields, name, file);
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs(120)))
        .build()
        .into();
    let mut req = agent.post(&url).header("Content-Type", &content_type);
    if let Some(k) = key {
        req = req.header("X-Api-Key", k);
    }
    let mut resp = req
        .send(&body[..])
        .with_context(|| format!("uploading {name} to {url}"))?;
    let status = resp.status();
    let text = resp
        .body_mut()
        .read_to_string()
        .unwrap_or_else(|e| format!("(unreadable answer: {e})"));
    if !status.is_success() {
        bail!(
            "{url} answered {status} to the upload of {name}: {}",
            text.chars().take(300).collect::<String>()
        );
    }
    Ok(format!(
        "uploaded {name} ({} bytes) to {url}: {status}{}",
        file.len(),
        if print { ", printing" } else { "" }
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn multipart_body_has_fields_file_and_a_fresh_boundary() {
        let (ct, body) = multipart(&[("print", "true")], "a.gcode", b"G28\n");
        let b = ct.strip_prefix("multipart/form-data; boundary=").unwrap();
        let text = String::from_utf8(body).unwrap();
        assert!(text.starts_with(&format!("--{b}\r\n")));
        assert!(text.contains("name=\"print\"\r\n\r\ntrue\r\n"));
        assert!(text.contains("filename=\"a.gcode\""));
        assert!(text.contains("\r\n\r\nG28\n\r\n"));
        assert!(text.ends_with(&format!("--{b}--\r\n")));
    }

    #[test]
    fn bad_names_are_refused_before_connecting() {
        for n in ["", "a/b.gcode", "x.txt"] {
            let e = upload(
                Host::Moonraker,
                "http://127.0.0.1:9",
                n,
                b"",
                false,
                false,
                None,
            );
            assert!(e.unwrap_err().to_string().contains("upload name"), "{n}");
        }
    }
}
