//! `asmkb serve` under load: the latency of `POST /missions/{id}/failures` on the WRS
//! example (p50/p99 over 1,000 requests on one cell), and requests per second with 8
//! cells reporting failures in parallel. Run with `cargo bench --bench serve`; the
//! figures go to BENCHMARKS.md. Each request is one HTTP/1.1 connection, as a simple
//! executor makes them.
//!
//! The failure reported is a grasp of the first part that fails again and again, so the
//! ladder climbs (rung 1 resumes, rung 2/3 replans with a new tree, rung 4 stops); the
//! cell's contingency starts over after the stop, so the mix of decisions repeats.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use asmkb::workspace::Workspace;

fn request(addr: SocketAddr, method: &str, path: &str, body: &str) -> (u16, String) {
    let mut s = TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(60))).ok();
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: bench\r\nConnection: close\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    )
    .expect("write");
    let mut out = String::new();
    s.read_to_string(&mut out).expect("read");
    let code = out
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = out
        .split_once("\r\n\r\n")
        .map(|(_, b)| b.to_string())
        .unwrap_or_default();
    (code, body)
}

fn post_cell(addr: SocketAddr, yaml: &str) -> (String, String) {
    let (code, body) = request(addr, "POST", "/missions", yaml);
    assert_eq!(code, 201, "{body}");
    let v: serde_json::Value = serde_json::from_str(&body).expect("json");
    let id = v["id"].as_str().expect("id").to_string();
    let (_, leaves) = request(addr, "GET", &format!("/missions/{id}/leaves"), "");
    let v: serde_json::Value = serde_json::from_str(&leaves).expect("json");
    let grasp = v["leaves"]
        .as_array()
        .expect("leaves")
        .iter()
        .find(|l| l["id"] == "Grasp")
        .and_then(|l| l["path"].as_str())
        .expect("a Grasp leaf")
        .to_string();
    (
        id,
        format!(r#"{{"node": {{"path": "{grasp}"}}, "done": []}}"#),
    )
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

fn main() {
    let home = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let yaml = std::fs::read_to_string(home.join("examples/wrs2020-belt-drive.yaml"))
        .expect("the WRS example");
    let (tx, rx) = std::sync::mpsc::channel();
    let ws = Workspace::shipped(&home);
    std::thread::spawn(move || {
        let settings = asmkb::serve::Settings {
            bind: SocketAddr::from(([127, 0, 0, 1], 0)),
            max_decisions: 1_000_000,
            ..Default::default()
        };
        asmkb::serve::serve(ws, settings, |a| tx.send(a).expect("send")).expect("serve");
    });
    let addr = rx.recv().expect("the server starts");
    let (id, report) = post_cell(addr, &yaml);
    let path = format!("/missions/{id}/failures");
    for _ in 0..20 {
        request(addr, "POST", &path, &report);
    }
    let mut lat = Vec::with_capacity(1000);
    let mut actions = std::collections::BTreeMap::new();
    for _ in 0..1000 {
        let t = Instant::now();
        let (code, body) = request(addr, "POST", &path, &report);
        lat.push(t.elapsed());
        assert_eq!(code, 200, "{body}");
        let v: serde_json::Value = serde_json::from_str(&body).expect("json");
        *actions
            .entry(v["action"].as_str().unwrap_or("?").to_string())
            .or_insert(0usize) += 1;
    }
    lat.sort();
    println!(
        "serve/failures (WRS, one cell, 1,000 requests): p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; actions {actions:?}",
        percentile(&lat, 0.5).as_secs_f64() * 1e3,
        percentile(&lat, 0.99).as_secs_f64() * 1e3,
        lat.last().expect("some").as_secs_f64() * 1e3,
    );
    let cells: Vec<(String, String)> = (0..8).map(|_| post_cell(addr, &yaml)).collect();
    let per = 250;
    let t = Instant::now();
    std::thread::scope(|s| {
        for (id, report) in &cells {
            s.spawn(move || {
                let path = format!("/missions/{id}/failures");
                for _ in 0..per {
                    let (code, body) = request(addr, "POST", &path, report);
                    assert_eq!(code, 200, "{body}");
                }
            });
        }
    });
    let secs = t.elapsed().as_secs_f64();
    println!(
        "serve/failures (WRS, 8 cells in parallel, {} requests): {:.0} requests/s",
        8 * per,
        (8 * per) as f64 / secs
    );
}
