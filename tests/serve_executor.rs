//! `asmkb serve` driven by a real BehaviorTree.CPP 4 executor (examples/btcpp_executor.py,
//! through behaviortreepy), and the HTTP contract's error answers (docs/SERVICE.md).
//!
//! Each test starts its own server on a free loopback port (`--bind 127.0.0.1:0`, the
//! address read from the first line of its standard output) and stops it with SIGTERM,
//! expecting a clean exit; a guard kills it if the test fails first.
//!
//! The executor runs each scenario of its simulated robot on both examples, and the test
//! asserts the exact sequence of (rung, action) decisions the server made and how the
//! run ended. The executor itself asserts that every `fullPath()` BehaviorTree.CPP gives
//! a leaf is in the server's leaves map with the same ID, for every tree revision it
//! loads (the server's reproduction of BT.CPP's numbering, checked against BT.CPP).

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::PathBuf;
use std::process::{Child, ChildStdout, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

const PAPER: &str = "examples/paper-example.yaml";
const WRS: &str = "examples/wrs2020-belt-drive.yaml";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(root().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

// ---------------------------------------------------------------------------------------
// The server, as a child process

/// A running `asmkb serve`; dropped without [`Server::stop`] (a failing test), it is
/// sent SIGTERM, then killed if it has not exited within a few seconds.
struct Server {
    child: Option<Child>,
    addr: String,
    _stdout: BufReader<ChildStdout>,
}

fn term(child: &Child) {
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
}

fn wait_for(child: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let start = Instant::now();
    loop {
        if let Ok(Some(s)) = child.try_wait() {
            return Some(s);
        }
        if start.elapsed() > limit {
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

impl Server {
    fn start(extra: &[&str]) -> Server {
        let mut child = Command::new(env!("CARGO_BIN_EXE_asmkb"))
            .args(["serve", "--bind", "127.0.0.1:0"])
            .args(extra)
            .current_dir(root())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("asmkb serve starts");
        let mut stdout = BufReader::new(child.stdout.take().expect("piped stdout"));
        let mut line = String::new();
        let n = stdout.read_line(&mut line);
        let addr = line
            .trim()
            .strip_prefix("asmkb serve: listening on http://")
            .map(str::to_string);
        let Some(addr) = addr.filter(|_| n.is_ok()) else {
            let _ = child.kill();
            let _ = child.wait();
            panic!("asmkb serve's first line is not the address it listens on: {line:?}");
        };
        Server {
            child: Some(child),
            addr,
            _stdout: stdout,
        }
    }

    /// SIGTERM, and the server's exit status (it must exit within 10 s).
    fn stop(mut self) -> ExitStatus {
        let mut child = self.child.take().expect("running");
        term(&child);
        match wait_for(&mut child, Duration::from_secs(10)) {
            Some(s) => s,
            None => {
                let _ = child.kill();
                let _ = child.wait();
                panic!("asmkb serve did not exit within 10 s of SIGTERM");
            }
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            term(&child);
            if wait_for(&mut child, Duration::from_secs(5)).is_none() {
                let _ = child.kill();
                let _ = child.wait();
            }
        }
    }
}

fn stop_cleanly(server: Server) {
    let status = server.stop();
    assert!(
        status.success(),
        "asmkb serve exited with {status} on SIGTERM"
    );
}

// ---------------------------------------------------------------------------------------
// A tiny HTTP/1.1 client (one request per connection)

struct Response {
    status: u16,
    headers: Vec<(String, String)>,
    body: String,
}

impl Response {
    fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    fn json(&self) -> Value {
        serde_json::from_str(&self.body)
            .unwrap_or_else(|e| panic!("not JSON ({e}): {} {}", self.status, self.body))
    }
}

fn dechunk(mut raw: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    loop {
        let Some(eol) = raw.windows(2).position(|w| w == b"\r\n") else {
            return out;
        };
        let size = std::str::from_utf8(&raw[..eol]).unwrap_or("0");
        let size =
            usize::from_str_radix(size.split(';').next().unwrap_or("0").trim(), 16).unwrap_or(0);
        raw = &raw[eol + 2..];
        if size == 0 || raw.len() < size {
            return out;
        }
        out.extend_from_slice(&raw[..size]);
        raw = raw.get(size + 2..).unwrap_or(&[]);
    }
}

fn http(addr: &str, method: &str, path: &str, body: &[u8]) -> Response {
    let mut s = TcpStream::connect(addr).unwrap_or_else(|e| panic!("connect {addr}: {e}"));
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let head = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    let mut req = head.into_bytes();
    req.extend_from_slice(body);
    // the server may answer (413) and close before it has read a long body
    let _ = s.write_all(&req);
    let mut raw = Vec::new();
    let mut buf = [0u8; 8192];
    loop {
        match s.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => raw.extend_from_slice(&buf[..n]),
            Err(e) if !raw.is_empty() => {
                eprintln!("reading {method} {path}: {e} after {} bytes", raw.len());
                break;
            }
            Err(e) => panic!("{method} {path}: {e}"),
        }
    }
    let split = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .unwrap_or_else(|| panic!("{method} {path}: no HTTP head in {raw:?}"));
    let head = String::from_utf8_lossy(&raw[..split]).to_string();
    let mut lines = head.split("\r\n");
    let status: u16 = lines
        .next()
        .and_then(|l| l.split(' ').nth(1))
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("{method} {path}: bad status line in {head:?}"));
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
        .collect();
    let rest = &raw[split + 4..];
    let chunked = headers.iter().any(|(k, v)| {
        k.eq_ignore_ascii_case("transfer-encoding") && v.eq_ignore_ascii_case("chunked")
    });
    let body = if chunked {
        dechunk(rest)
    } else {
        let len = headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case("content-length"))
            .and_then(|(_, v)| v.parse().ok())
            .unwrap_or(rest.len());
        rest[..len.min(rest.len())].to_vec()
    };
    Response {
        status,
        headers,
        body: String::from_utf8_lossy(&body).to_string(),
    }
}

fn error_code(r: &Response) -> String {
    r.json()["error"]["code"].as_str().unwrap_or("").to_string()
}

fn post_mission(addr: &str, yaml: &str) -> String {
    let r = http(addr, "POST", "/missions", yaml.as_bytes());
    assert_eq!(r.status, 201, "{}", r.body);
    r.json()["id"].as_str().expect("an id").to_string()
}

// ---------------------------------------------------------------------------------------
// The HTTP contract's error answers

#[test]
fn unknown_mission_is_404_json() {
    let server = Server::start(&[]);
    for (method, path) in [
        ("GET", "/missions/m999/tree"),
        ("GET", "/missions/m999/plan"),
        ("GET", "/missions/m999/leaves"),
        ("DELETE", "/missions/m999"),
    ] {
        let r = http(&server.addr, method, path, b"");
        assert_eq!(r.status, 404, "{method} {path}: {}", r.body);
        assert_eq!(
            error_code(&r),
            "unknown-mission",
            "{method} {path}: {}",
            r.body
        );
        let message = r.json()["error"]["message"]
            .as_str()
            .unwrap_or("")
            .to_string();
        assert!(message.contains("m999"), "{message}");
    }
    let r = http(&server.addr, "GET", "/health", b"");
    assert_eq!(r.status, 200, "{}", r.body);
    assert_eq!(r.json()["status"], "ok");
    stop_cleanly(server);
}

#[test]
fn invalid_mission_is_422_with_diagnostics() {
    let server = Server::start(&[]);
    let yaml = read(WRS).replacen("type: screwing", "type: screwnig", 1);
    let r = http(&server.addr, "POST", "/missions", yaml.as_bytes());
    assert_eq!(r.status, 422, "{}", r.body);
    let errors = r.json()["errors"].as_array().cloned().unwrap_or_default();
    let typo = errors
        .iter()
        .find(|d| d["code"] == "unknown-attachment-type")
        .unwrap_or_else(|| panic!("no unknown-attachment-type diagnostic in {}", r.body));
    assert_eq!(typo["file"], "<request>", "{typo}");
    assert_eq!(typo["severity"], "error", "{typo}");
    assert!(
        typo["message"].as_str().unwrap_or("").contains("screwnig"),
        "{typo}"
    );
    assert!(
        typo["hint"].as_str().unwrap_or("").contains("screwing"),
        "{typo}"
    );
    // nothing was kept: the server holds no mission
    let id = post_mission(&server.addr, &read(PAPER));
    let n: u64 = id.trim_start_matches('m').parse().expect("ids are m<N>");
    for k in 1..n {
        let r = http(&server.addr, "GET", &format!("/missions/m{k}/plan"), b"");
        assert_eq!(r.status, 404, "m{k}: {}", r.body);
    }
    stop_cleanly(server);
}

#[test]
fn body_over_max_body_is_413() {
    let server = Server::start(&["--max-body", "1000"]);
    let yaml = read(WRS);
    assert!(yaml.len() > 1000);
    let r = http(&server.addr, "POST", "/missions", yaml.as_bytes());
    assert_eq!(r.status, 413, "{}", r.body);
    assert_eq!(error_code(&r), "body-too-large", "{}", r.body);
    // a body under the bound is taken
    let paper = read(PAPER);
    assert!(paper.len() <= 1000);
    post_mission(&server.addr, &paper);
    stop_cleanly(server);
}

#[test]
fn malformed_failure_report_is_400() {
    let server = Server::start(&[]);
    let id = post_mission(&server.addr, &read(PAPER));
    let path = format!("/missions/{id}/failures");
    for body in [&b"{\"node\": "[..], b"not json at all", b"[1, 2"] {
        let r = http(&server.addr, "POST", &path, body);
        assert_eq!(
            r.status,
            400,
            "{}: {}",
            String::from_utf8_lossy(body),
            r.body
        );
        assert_eq!(error_code(&r), "bad-json", "{}", r.body);
    }
    // JSON, but not a report: no `node`, or `done` not a list of ids
    for body in [&b"{\"done\": []}"[..], b"{\"node\": {}, \"done\": \"a0\"}"] {
        let r = http(&server.addr, "POST", &path, body);
        assert_eq!(
            r.status,
            400,
            "{}: {}",
            String::from_utf8_lossy(body),
            r.body
        );
        assert_eq!(error_code(&r), "bad-report", "{}", r.body);
    }
    stop_cleanly(server);
}

#[test]
fn revision_zero_is_the_nominal_tree_after_a_replace() {
    let server = Server::start(&[]);
    let a = &server.addr;
    let id = post_mission(a, &read(PAPER));
    let nominal = http(a, "GET", &format!("/missions/{id}/tree"), b"");
    assert_eq!(nominal.status, 200);
    assert_eq!(nominal.header("x-asmkb-revision"), Some("0"));
    // a0 done first is out of order: a mission-level contingency with a new tree
    let report = br#"{"node": {"path": "", "id": "", "ports": {}}, "done": ["a0"]}"#;
    let r = http(a, "POST", &format!("/missions/{id}/failures"), report);
    assert_eq!(r.status, 200, "{}", r.body);
    let answer = r.json();
    assert_eq!(answer["action"], "replace-tree", "{answer}");
    assert_eq!(answer["revision"], 1, "{answer}");
    let replaced = answer["tree"].as_str().expect("the new tree").to_string();
    assert_ne!(replaced, nominal.body);

    let latest = http(a, "GET", &format!("/missions/{id}/tree"), b"");
    assert_eq!(latest.header("x-asmkb-revision"), Some("1"));
    assert_eq!(latest.body, replaced);
    let zero = http(a, "GET", &format!("/missions/{id}/tree?revision=0"), b"");
    assert_eq!(zero.status, 200, "{}", zero.body);
    assert_eq!(zero.header("x-asmkb-revision"), Some("0"));
    assert_eq!(zero.body, nominal.body);
    let leaves0 = http(a, "GET", &format!("/missions/{id}/leaves?revision=0"), b"").json();
    assert_eq!(leaves0["revision"], 0);
    let plan0 = http(a, "GET", &format!("/missions/{id}/plan?revision=0"), b"").json();
    assert_eq!(plan0["revision"], 0);
    let missing = http(a, "GET", &format!("/missions/{id}/tree?revision=2"), b"");
    assert_eq!(missing.status, 404, "{}", missing.body);
    assert_eq!(error_code(&missing), "unknown-revision");

    let gone = http(a, "DELETE", &format!("/missions/{id}"), b"");
    assert_eq!(gone.status, 204);
    let after = http(a, "GET", &format!("/missions/{id}/tree?revision=0"), b"");
    assert_eq!(after.status, 404);
    stop_cleanly(server);
}

// ---------------------------------------------------------------------------------------
// The BehaviorTree.CPP executor

/// Whether python3 with behaviortreepy can run the executor. In CI (`CI` set) a missing
/// one fails the test; locally the test says why and passes without running it.
fn python_ready() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import behaviortreepy"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        let why = "python3 with behaviortreepy is not available \
                   (pip install behaviortreepy==0.1.4)";
        assert!(
            std::env::var_os("CI").is_none(),
            "{why}: CI must run the executor"
        );
        eprintln!("serve_executor: skipping the executor scenarios: {why}");
    }
    ok
}

struct Run {
    code: Option<i32>,
    events: Vec<Value>,
    stderr: String,
}

impl Run {
    fn end(&self) -> &Value {
        self.events
            .iter()
            .rev()
            .find(|e| e["event"] == "end")
            .unwrap_or_else(|| {
                panic!(
                    "no end event (exit {:?}, {} events); stderr: {}",
                    self.code,
                    self.events.len(),
                    self.stderr
                )
            })
    }

    fn decisions(&self) -> Vec<(u64, String)> {
        self.events
            .iter()
            .filter(|e| e["event"] == "decision")
            .map(|e| {
                (
                    e["rung"].as_u64().unwrap_or(0),
                    e["action"].as_str().unwrap_or("").to_string(),
                )
            })
            .collect()
    }

    fn made(&self) -> Vec<String> {
        self.end()["made"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|v| v.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default()
    }
}

fn executor(addr: &str, mission: &str, scenario: &str, extra: &[&str]) -> Run {
    let log = tempfile::NamedTempFile::new().expect("a temp file");
    let out = Command::new("python3")
        .arg(root().join("examples/btcpp_executor.py"))
        .args(["--server", &format!("http://{addr}")])
        .args(["--mission", &root().join(mission).to_string_lossy()])
        .args(["--scenario", scenario])
        .args(extra)
        .args(["--log", &log.path().to_string_lossy()])
        .current_dir(root())
        .output()
        .expect("python3 runs");
    let text = std::fs::read_to_string(log.path()).unwrap_or_default();
    let events = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("log line {l:?}: {e}")))
        .collect();
    Run {
        code: out.status.code(),
        events,
        stderr: String::from_utf8_lossy(&out.stderr).to_string(),
    }
}

fn resume(n: usize) -> Vec<(u64, String)> {
    vec![(1, "resume".to_string()); n]
}

fn seq(s: &[(u64, &str)]) -> Vec<(u64, String)> {
    s.iter().map(|(r, a)| (*r, a.to_string())).collect()
}

fn expect(run: &Run, what: &str, decisions: &[(u64, String)], result: &str, code: i32) {
    let end = run.end();
    assert_eq!(
        run.decisions(),
        decisions,
        "{what}: decisions; end {end}; stderr: {}",
        run.stderr
    );
    assert_eq!(
        end["result"], result,
        "{what}: {end}; stderr: {}",
        run.stderr
    );
    assert_eq!(run.code, Some(code), "{what}: exit; stderr: {}", run.stderr);
    // one tree per revision: the nominal one, then one per replace-tree
    let trees: Vec<u64> = run
        .events
        .iter()
        .filter(|e| e["event"] == "tree")
        .filter_map(|e| e["revision"].as_u64())
        .collect();
    let replaced = decisions
        .iter()
        .filter(|(_, a)| a == "replace-tree")
        .count();
    assert_eq!(
        trees,
        (0..=replaced as u64).collect::<Vec<_>>(),
        "{what}: trees loaded"
    );
}

#[test]
fn btcpp_executor_scenarios() {
    if !python_ready() {
        return;
    }
    let server = Server::start(&[]);
    let a = server.addr.clone();
    let climb = {
        let mut v = resume(3);
        v.extend(seq(&[
            (2, "replace-tree"),
            (3, "replace-tree"),
            (4, "stop"),
        ]));
        v
    };
    for (mission, found) in [(PAPER, "a0"), (WRS, "motor_plate_screw1")] {
        let nominal = executor(&a, mission, "nominal", &[]);
        expect(&nominal, &format!("{mission} nominal"), &[], "success", 0);
        let all = nominal.made();
        assert!(!all.is_empty(), "{mission}: nothing was attached");
        let as_set = |v: &[String]| {
            let mut v = v.to_vec();
            v.sort();
            v
        };

        // a Grasp failing throughout three runs: the ladder's first rung three times
        let run = executor(&a, mission, "grasp-fails-3", &[]);
        expect(
            &run,
            &format!("{mission} grasp-fails-3"),
            &resume(3),
            "success",
            0,
        );
        assert_eq!(as_set(&run.made()), as_set(&all), "{mission}: all attached");
        let failures: Vec<&Value> = run
            .events
            .iter()
            .filter(|e| e["event"] == "failure")
            .collect();
        assert!(
            failures.iter().all(|f| f["node"]["id"] == "Grasp"),
            "{mission}: the failed leaf reported is the Grasp: {failures:?}"
        );

        // an attachment found made before its turn: a mission-level contingency
        let run = executor(&a, mission, "out-of-order", &["--found-done", found]);
        expect(
            &run,
            &format!("{mission} out-of-order"),
            &seq(&[(3, "replace-tree")]),
            "success",
            0,
        );
        let decision = run
            .events
            .iter()
            .find(|e| e["event"] == "decision")
            .expect("a decision");
        assert_eq!(decision["level"], "mission", "{decision}");
        assert_eq!(decision["kind"], "out-of-order", "{decision}");
        let first = &run.events.iter().find(|e| e["event"] == "failure").unwrap()["done"];
        assert_eq!(
            first,
            &serde_json::json!([found]),
            "{mission}: done reported"
        );
        assert_eq!(as_set(&run.made()), as_set(&all), "{mission}: all attached");
        if mission == WRS {
            // the screw found made before its plate is on the base was undone, then
            // made in its turn
            let made = run.made();
            let at = |x: &str| made.iter().position(|m| m == x);
            assert!(
                at("motor_plate_on_base") < at("motor_plate_screw1"),
                "the screw was not undone and made again after the plate: {made:?}"
            );
        }

        // a Grasp that never works: rung 1 three times, rungs 2 and 3, then a stop
        let run = executor(&a, mission, "persistent", &[]);
        expect(&run, &format!("{mission} persistent"), &climb, "stopped", 2);
    }
    stop_cleanly(server);
}
