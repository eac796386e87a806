//! A real SPARQL store in the tests: Oxigraph's server (`pip install oxigraph`, whose
//! `oxigraph serve` is a SPARQL 1.1 server with persistent storage), started on a free
//! loopback port in a temporary folder and killed when the test ends. Outside CI a
//! missing `oxigraph` binary skips these tests with the reason printed; under
//! `CI=true` it fails them.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{asmkb, home};

/// The store: killed (and waited for) on drop.
struct Server {
    child: Option<Child>,
    port: u16,
    dir: PathBuf,
}

impl Server {
    fn url(&self) -> String {
        format!("http://127.0.0.1:{}/query", self.port)
    }

    /// Starts `oxigraph serve` on `dir` at `port` (0: a free one); waits until it
    /// answers.
    fn start_at(dir: &Path, port: u16) -> Option<Server> {
        let port = if port == 0 { free_port() } else { port };
        let child = match Command::new("oxigraph")
            .args(["serve", "--location"])
            .arg(dir)
            .args(["--bind", &format!("127.0.0.1:{port}")])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
        {
            Ok(c) => c,
            Err(e) => {
                let why = format!(
                    "the `oxigraph` server binary is not available ({e}); `python3 -m pip install oxigraph==0.5.13` provides it"
                );
                if std::env::var("CI").is_ok_and(|v| v == "true") {
                    panic!("{why}");
                }
                eprintln!("skipped: {why}");
                return None;
            }
        };
        let s = Server {
            child: Some(child),
            port,
            dir: dir.to_path_buf(),
        };
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(30) {
            if http("GET", port, "/query?query=ASK%7B%7D", "", "").is_some_and(|(st, _)| st == 200)
            {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        panic!("oxigraph serve did not answer on port {port} within 30 s");
    }

    fn start(dir: &Path) -> Option<Server> {
        Server::start_at(dir, 0)
    }

    fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// A SELECT's bindings, through the store's own protocol.
    fn select(&self, q: &str) -> Vec<serde_json::Value> {
        let (status, body) = http("POST", self.port, "/query", "application/sparql-query", q)
            .expect("the store answers");
        assert_eq!(status, 200, "{body}");
        let v: serde_json::Value = serde_json::from_str(&body).expect("SPARQL JSON");
        v["results"]["bindings"]
            .as_array()
            .cloned()
            .unwrap_or_default()
    }

    fn count(&self, q: &str) -> u64 {
        let rows = self.select(q);
        rows[0]["n"]["value"].as_str().unwrap().parse().unwrap()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.kill();
    }
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

/// A minimal HTTP/1.1 exchange on loopback: (status, body).
fn http(method: &str, port: u16, path: &str, ct: &str, body: &str) -> Option<(u16, String)> {
    let mut s = TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(30))).ok()?;
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nAccept: application/sparql-results+json\r\nContent-Type: {ct}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    s.write_all(req.as_bytes()).ok()?;
    let mut out = Vec::new();
    s.read_to_end(&mut out).ok()?;
    let text = String::from_utf8_lossy(&out).into_owned();
    let status = text.split(' ').nth(1)?.parse().ok()?;
    let (head, rest) = text.split_once("\r\n\r\n")?;
    let body = if head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked")
    {
        dechunk(rest)
    } else {
        rest.to_string()
    };
    Some((status, body))
}

fn dechunk(mut s: &str) -> String {
    let mut out = String::new();
    while let Some((size, rest)) = s.split_once("\r\n") {
        let n = usize::from_str_radix(size.trim(), 16).unwrap_or(0);
        if n == 0 || rest.len() < n {
            break;
        }
        out += &rest[..n];
        s = rest[n..].trim_start_matches("\r\n");
    }
    out
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn ok(o: &Output) -> String {
    let (out, err) = text(o);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(o.status.code(), Some(0), "stdout:\n{out}\nstderr:\n{err}");
    out
}

fn push(s: &Server) {
    let out = ok(&asmkb(&[
        "kb",
        "push",
        "--kb-endpoint",
        &s.url(),
        "--write-inferred",
    ]));
    assert!(out.contains("graphs pushed to"), "{out}");
    // the inferred graph is written, and left out when the KB is read back
    let inferred = s.count("SELECT (COUNT(*) AS ?n) WHERE { GRAPH <https://w3id.org/asmkb/graph/inferred> { ?s ?p ?o } }");
    assert!(inferred > 100, "{inferred} inferred triples");
}

const EPISODES: &str = "SELECT (COUNT(DISTINCT ?e) AS ?n) WHERE { GRAPH ?g { ?e a <https://w3id.org/asmkb/episode#Episode> } }";

#[test]
fn the_readme_tour_from_a_store_equals_the_tour_from_files() {
    let dir = tempfile::tempdir().unwrap();
    let Some(s) = Server::start(dir.path()) else {
        return;
    };
    push(&s);
    let graphs = s.count("SELECT (COUNT(DISTINCT ?g) AS ?n) WHERE { GRAPH ?g { ?s ?p ?o } }");
    assert_eq!(graphs, 16, "15 files and the inferred graph");
    // pushing again replaces each graph: nothing doubles
    let triples = s.count("SELECT (COUNT(*) AS ?n) WHERE { GRAPH ?g { ?s ?p ?o } }");
    push(&s);
    assert_eq!(
        s.count("SELECT (COUNT(*) AS ?n) WHERE { GRAPH ?g { ?s ?p ?o } }"),
        triples
    );
    // graph names are stable IRIs, never local paths
    let rows = s.select("SELECT DISTINCT ?g WHERE { GRAPH ?g { ?s ?p ?o } }");
    for r in &rows {
        let g = r["g"]["value"].as_str().unwrap();
        assert!(g.starts_with("https://w3id.org/asmkb/graph/"), "{g}");
    }
    let url = s.url();
    let tour: &[&[&str]] = &[
        &["check", "examples/paper-example.yaml"],
        &["skills", "examples/paper-example.yaml"],
        &[
            "skills",
            "examples/paper-example.yaml",
            "--attachment",
            "a1",
            "--explain",
        ],
        &["plan", "examples/paper-example.yaml"],
        &["plan", "examples/paper-example.yaml", "--done", "a2"],
        &["bt", "examples/paper-example.yaml"],
        &["run", "examples/paper-example.yaml"],
        &[
            "run",
            "examples/paper-example.yaml",
            "--inject",
            "not-detected@pC",
            "--explain",
        ],
        &[
            "explain",
            "asm:applicableSkill(m:a1, asm:screw)",
            "--mission",
            "examples/paper-example.yaml",
        ],
        &[
            "query",
            "SELECT ?t WHERE { ?t rdfs:subClassOf asm:Screw } ORDER BY ?t",
        ],
    ];
    for args in tour {
        let files = asmkb(args);
        let mut with = args.to_vec();
        with.extend(["--kb-endpoint", &url]);
        let store = asmkb(&with);
        assert_eq!(
            files.status.code(),
            store.status.code(),
            "{args:?}: {}",
            text(&store).1
        );
        // the same output, but for the provenance labels: a file's path and line
        // against the graph's IRI at the endpoint
        let label = |s: &str| -> String {
            let mut out = String::new();
            for line in s.lines() {
                let l = line
                    .replace(&format!(" at {url}"), "")
                    .replace("<https://w3id.org/asmkb/graph/", "");
                // `ontology/core.ttl:12` -> `ontology/core.ttl`; `...ttl>` -> `...ttl`
                let mut t = String::new();
                let mut rest = l.as_str();
                while let Some(i) = rest.find(".ttl") {
                    t += &rest[..i + 4];
                    rest = &rest[i + 4..];
                    rest = rest.trim_start_matches('>');
                    if let Some(r) = rest.strip_prefix(':') {
                        rest = r.trim_start_matches(|c: char| c.is_ascii_digit());
                    }
                }
                t += rest;
                out += &t;
                out += "\n";
            }
            out
        };
        let (a, b) = (text(&files).0, text(&store).0);
        assert_eq!(label(&a), label(&b), "{args:?}");
    }
    // a graph read from the store is named, with its endpoint, where a proof cites it
    let o = asmkb(&[
        "skills",
        "examples/paper-example.yaml",
        "--attachment",
        "a1",
        "--explain",
        "--kb-endpoint",
        &url,
    ]);
    let out = ok(&o);
    assert!(
        out.contains(&format!(
            "<https://w3id.org/asmkb/graph/kb/catalog.ttl> at {url}"
        )),
        "{out}"
    );
    // --kb-graph reads only the graphs named: the catalog from the store, the rest
    // from the files
    let o = asmkb(&[
        "check",
        "--kb-endpoint",
        &url,
        "--kb-graph",
        "https://w3id.org/asmkb/graph/kb/catalog.ttl",
    ]);
    let out = ok(&o);
    assert!(out.contains("from 15 files"), "{out}");
    // alone, the ontology's core misses the terms other files declare: each error
    // names the graph and the endpoint, and no line of a file that does not exist
    let o = asmkb(&[
        "check",
        "--no-kb",
        "--kb-endpoint",
        &url,
        "--kb-graph",
        "https://w3id.org/asmkb/graph/ontology/core.ttl",
    ]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!(
            "<https://w3id.org/asmkb/graph/ontology/core.ttl> at {url}: error[unknown-term]"
        )),
        "{err}"
    );
}

#[test]
fn two_hundred_eval_trials_are_recorded_and_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let Some(s) = Server::start(dir.path()) else {
        return;
    };
    let o = asmkb(&[
        "eval",
        "examples/paper-example.yaml",
        "--trials",
        "200",
        "--arms",
        "repairs",
        "--fault-rate",
        "0.1",
        "-q",
        "--record-to",
        &s.url(),
        "--cell",
        "cell-a",
    ]);
    ok(&o);
    assert!(
        text(&o).1.contains("recorded 200 episodes"),
        "{}",
        text(&o).1
    );
    assert_eq!(s.count(EPISODES), 200);
    // one graph per episode, each whole (its status and end time are there)
    assert_eq!(
        s.count("SELECT (COUNT(DISTINCT ?g) AS ?n) WHERE { GRAPH ?g { ?e a <https://w3id.org/asmkb/episode#Episode> ; <https://w3id.org/asmkb/episode#status> ?st ; <http://www.w3.org/ns/prov#endedAtTime> ?t } }"),
        200
    );
    let trials = s.count("SELECT (COUNT(DISTINCT ?t) AS ?n) WHERE { GRAPH ?g { ?e <https://w3id.org/asmkb/episode#trial> ?t ; <https://w3id.org/asmkb/episode#cell> \"cell-a\" } }");
    assert_eq!(trials, 200);
    // and the statistics of the KB's query over them
    let o = asmkb(&["stats", "--kb-endpoint", &s.url(), "--json"]);
    let v: serde_json::Value = serde_json::from_str(&ok(&o)).expect("JSON");
    let rows = v["rows"].as_array().expect("rows");
    assert!(!rows.is_empty(), "{v}");
    assert!(rows.iter().all(|r| r["cell"] == "cell-a"), "{v}");
    let decided: u64 = rows.iter().map(|r| r["trials"].as_u64().unwrap()).sum();
    let decisions = s.count("SELECT (COUNT(?d) AS ?n) WHERE { GRAPH ?g { ?e <https://w3id.org/asmkb/episode#decision> ?d . ?d <https://w3id.org/asmkb/episode#repair> ?r } }");
    assert_eq!(decided, decisions);
    // reading the KB from the store leaves the episodes out
    let o = asmkb(&["check", "--kb-endpoint", &s.url()]);
    assert!(ok(&o).contains("from 15 files"), "{}", text(&o).0);
}

#[test]
fn a_store_killed_mid_recording_loses_nothing_recorded_and_the_run_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let Some(mut s) = Server::start(dir.path()) else {
        return;
    };
    let port = s.port;
    let url = s.url();
    let eval = Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .args([
            "eval",
            "examples/paper-example.yaml",
            "--trials",
            "100000",
            "--arms",
            "repairs",
            "--threads",
            "1",
            "-q",
            "--record-to",
            &url,
            "--cell",
            "killed",
            "--home",
        ])
        .arg(home())
        .current_dir(home())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t = Instant::now();
    let mut before = 0;
    while t.elapsed() < Duration::from_secs(60) && before < 20 {
        std::thread::sleep(Duration::from_millis(100));
        before = s.count(EPISODES);
    }
    assert!(before >= 20, "only {before} episodes after 60 s");
    s.kill();
    let out = eval.wait_with_output().unwrap();
    let (_, err) = text(&out);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(out.status.code(), Some(4), "{err}");
    let update = url.replace("/query", "/update");
    assert!(
        err.contains(&update) && err.contains("recorded before it are kept"),
        "{err}"
    );
    // the same location again: every episode written is there, whole
    let s = Server::start_at(&s.dir, port).expect("restart");
    let after = s.count(EPISODES);
    assert!(after >= before, "{after} < {before}");
    let whole = s.count("SELECT (COUNT(DISTINCT ?g) AS ?n) WHERE { GRAPH ?g { ?e a <https://w3id.org/asmkb/episode#Episode> ; <http://www.w3.org/ns/prov#endedAtTime> ?t } }");
    assert_eq!(whole, after);
    let n: u64 = err
        .split_whitespace()
        .zip(err.split_whitespace().skip(1))
        .find(|(_, w)| *w == "episodes" || *w == "episode")
        .and_then(|(n, _)| n.parse().ok())
        .expect("the count of episodes recorded");
    // (a write the store applied as it died may have lost its answer)
    assert!(
        after == n || after == n + 1,
        "{after} in the store, {n} reported: {err}"
    );
}

#[test]
fn two_recorders_into_one_store_do_not_clash() {
    let dir = tempfile::tempdir().unwrap();
    let Some(s) = Server::start(dir.path()) else {
        return;
    };
    let url = s.url();
    let spawn = |cell: &str| {
        Command::new(env!("CARGO_BIN_EXE_asmkb"))
            .args([
                "eval",
                "examples/paper-example.yaml",
                "--trials",
                "40",
                "--arms",
                "repairs",
                "--seed",
                "3",
                "-q",
                "--record-to",
                &url,
                "--cell",
                cell,
                "--home",
            ])
            .arg(home())
            .current_dir(home())
            .output()
    };
    let (a, b) = std::thread::scope(|sc| {
        let a = sc.spawn(|| spawn("left"));
        let b = sc.spawn(|| spawn("right"));
        (a.join().unwrap().unwrap(), b.join().unwrap().unwrap())
    });
    ok(&a);
    ok(&b);
    // the same seed, so the same trials: but 80 episodes, 40 per cell
    assert_eq!(s.count(EPISODES), 80);
    for cell in ["left", "right"] {
        assert_eq!(
            s.count(&format!("SELECT (COUNT(DISTINCT ?e) AS ?n) WHERE {{ GRAPH ?g {{ ?e <https://w3id.org/asmkb/episode#cell> \"{cell}\" }} }}")),
            40
        );
    }
}

/// A second rung-1 repair of grasp failures, dearer than retryGrasp (so the prior
/// picks retryGrasp first).
const WIDER: &str = "@prefix asm: <https://w3id.org/asmkb/ontology#> .
@prefix kb: <https://w3id.org/asmkb/kb#> .
@prefix rdfs: <http://www.w3.org/2000/01/rdf-schema#> .
kb:regraspWiderAperture a asm:RepairStrategy ;
    rdfs:label \"regrasp with a wider aperture\"@en ;
    rdfs:comment \"Grasp failed: open wider and grasp again.\"@en ;
    asm:repairs asm:graspFailed ;
    asm:ladderRung 1 ; asm:maxAttempts 3 ; asm:cost 1.5 .
";

#[test]
fn repairs_learn_from_recorded_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let Some(s) = Server::start(dir.path()) else {
        return;
    };
    let url = s.url();
    let kb = dir.path().join("wider.ttl");
    std::fs::write(&kb, WIDER).unwrap();
    let kb = kb.to_str().unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec![
            "run",
            "examples/paper-example.yaml",
            "--kb",
            kb,
            "--inject",
            "grasp-failed@pB:12",
            "--explain",
            "--cell",
            "cell-7",
        ];
        args.extend_from_slice(extra);
        asmkb(&args)
    };
    // the prior: retryGrasp first (cheaper); it keeps failing, the wider regrasp
    // recovers
    let o = run(&[]);
    let (out, err) = text(&o);
    assert!(!err.contains("panicked"), "{err}");
    assert!(out.contains("retryGrasp"), "{out}");
    for _ in 0..20 {
        let o = run(&["--record-to", &url]);
        assert!(!text(&o).1.contains("panicked"));
    }
    assert_eq!(s.count(EPISODES), 20);
    let o = asmkb(&["stats", "--kb-endpoint", &url, "--kb", kb]);
    let table = ok(&o);
    assert!(
        table.contains("kb:retryGrasp") && table.contains("kb:regraspWiderAperture"),
        "{table}"
    );
    // now the record decides: the wider regrasp first, with the statistics in the proof
    let o = run(&["--episodes", &url]);
    let (out, _) = text(&o);
    assert!(
        out.contains("chose regraspWiderAperture over retryGrasp: 20 of 20 recovered in past episodes on this cell, against 0 of 20"),
        "{out}"
    );
    // another cell has no record: the prior again
    let o = asmkb(&[
        "run",
        "examples/paper-example.yaml",
        "--kb",
        kb,
        "--inject",
        "grasp-failed@pB:12",
        "--explain",
        "--cell",
        "cell-8",
        "--episodes",
        &url,
    ]);
    assert!(
        !text(&o).0.contains("chose regraspWiderAperture"),
        "{}",
        text(&o).0
    );
}

#[test]
fn bad_stores_are_clear_errors_never_panics() {
    // nothing listens
    let port = free_port();
    let dead = format!("http://127.0.0.1:{port}/query");
    let o = asmkb(&["check", "--kb-endpoint", &dead]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(4), "{err}");
    assert!(
        err.contains(&dead) && err.contains("cannot reach the store"),
        "{err}"
    );
    // a password in the URL is refused, and never printed
    let o = asmkb(&[
        "check",
        "--kb-endpoint",
        &format!("http://me:hunter2@127.0.0.1:{port}/query"),
    ]);
    let (_, err) = text(&o);
    assert_ne!(o.status.code(), Some(0));
    assert!(
        !err.contains("hunter2") && err.contains("ASMKB_STORE_USER"),
        "{err}"
    );
    // a fake server answering what it is told to
    for (status, ct, body, code, needle) in [
        (
            200,
            "text/html",
            "<html>hello</html>",
            4,
            "not SPARQL results JSON",
        ),
        (
            200,
            "application/sparql-results+json",
            "{not json",
            4,
            "does not parse",
        ),
        (
            200,
            "application/json",
            "{\"a\": 1}",
            4,
            "not SPARQL results",
        ),
        (401, "text/plain", "who are you", 1, "HTTP 401"),
        (500, "text/plain", "boom", 4, "HTTP 500"),
        (404, "text/plain", "no such page", 1, "HTTP 404"),
        // (0: a graph list first, then this as the graph's N-Triples)
        (
            0,
            "application/n-triples",
            "<a> <b> this is not N-Triples",
            4,
            "N-Triples that do not parse",
        ),
    ] {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = l.local_addr().unwrap().port();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let st = stop.clone();
        l.set_nonblocking(true).unwrap();
        let server = std::thread::spawn(move || {
            let mut served = 0;
            while !st.load(std::sync::atomic::Ordering::Relaxed) {
                match l.accept() {
                    Ok((mut c, _)) => {
                        c.set_nonblocking(false).unwrap();
                        c.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
                        let mut buf = [0u8; 65536];
                        let _ = c.read(&mut buf);
                        served += 1;
                        let (status, ct, body) = match status {
                            0 if served == 1 => (
                                200,
                                "application/sparql-results+json",
                                r#"{"head": {"vars": ["g"]}, "results": {"bindings": [{"g": {"type": "uri", "value": "http://example.org/g"}}]}}"#,
                            ),
                            0 => (200, ct, body),
                            _ => (status, ct, body),
                        };
                        let _ = write!(
                            c,
                            "HTTP/1.1 {status} X\r\nContent-Type: {ct}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
                            body.len()
                        );
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(10)),
                }
            }
        });
        let url = format!("http://127.0.0.1:{port}/query");
        let o = asmkb(&["check", "--kb-endpoint", &url]);
        let (_, err) = text(&o);
        assert!(!err.contains("panicked"), "{err}");
        assert_eq!(o.status.code(), Some(code), "{status} {ct}: {err}");
        assert!(
            err.contains(&url) && err.contains(needle),
            "{status} {ct}: {err}"
        );
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        server.join().unwrap();
    }
    // credentials from the environment are sent, and never printed; a store that
    // refuses them says so
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = l.local_addr().unwrap().port();
    let seen = std::thread::spawn(move || {
        let (mut c, _) = l.accept().unwrap();
        c.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut buf = [0u8; 65536];
        let n = c.read(&mut buf).unwrap_or(0);
        let _ = write!(
            c,
            "HTTP/1.1 401 X\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
        );
        String::from_utf8_lossy(&buf[..n]).into_owned()
    });
    let url = format!("http://127.0.0.1:{port}/query");
    let o = Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .args(["check", "--kb-endpoint", &url, "--home"])
        .arg(home())
        .env("ASMKB_STORE_USER", "robot")
        .env("ASMKB_STORE_PASSWORD", "s3cret")
        .output()
        .unwrap();
    let request = seen.join().unwrap();
    // base64("robot:s3cret")
    assert!(
        request
            .to_ascii_lowercase()
            .contains("authorization: basic ")
            && request.contains(" cm9ib3Q6czNjcmV0"),
        "{request}"
    );
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("HTTP 401") && err.contains("were refused"),
        "{err}"
    );
    assert!(!err.contains("s3cret") && !out.contains("s3cret"), "{err}");
    // a store that takes the request and never answers: the timeout, retried
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = l.local_addr().unwrap().port();
    let hold = std::thread::spawn(move || {
        let mut held = Vec::new();
        l.set_nonblocking(true).unwrap();
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(8) {
            if let Ok((c, _)) = l.accept() {
                held.push(c);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        held.len()
    });
    let url = format!("http://127.0.0.1:{port}/query");
    let t = Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .args(["check", "--kb-endpoint", &url, "--home"])
        .arg(home())
        .env("ASMKB_STORE_TIMEOUT", "0.5")
        .output()
        .unwrap();
    let took = t.elapsed();
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(4), "{err}");
    assert!(
        err.contains(&url) && err.contains("tried 3 time(s)"),
        "{err}"
    );
    assert!(took < Duration::from_secs(8), "{took:?}");
    assert_eq!(hold.join().unwrap(), 3, "three attempts");
    // a record target that cannot be written: the run's report, then the error
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("no/such/folder/episodes.ttl");
    let o = asmkb(&[
        "run",
        "examples/paper-example.yaml",
        "--record-to",
        bad.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(4), "{err}");
    assert!(out.contains("SUCCESS") || out.contains("goal"), "{out}");
    assert!(err.contains("cannot record the episode"), "{err}");
}

#[test]
fn episodes_recorded_to_a_file_give_statistics_without_a_store() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("episodes.ttl");
    let f = file.to_str().unwrap();
    // two recorders appending to one file at once: whole episodes, never interleaved
    let outs: Vec<Output> = std::thread::scope(|sc| {
        let hs: Vec<_> = ["1", "2"]
            .into_iter()
            .map(|seed| {
                sc.spawn(move || {
                    asmkb(&[
                        "eval",
                        "examples/paper-example.yaml",
                        "--trials",
                        "30",
                        "--arms",
                        "repairs",
                        "--seed",
                        seed,
                        "-q",
                        "--record-to",
                        f,
                        "--cell",
                        "bench",
                    ])
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for o in &outs {
        ok(o);
    }
    let text_ = std::fs::read_to_string(&file).unwrap();
    assert_eq!(text_.matches("# episode <").count(), 60);
    let o = asmkb(&["stats", "--episodes", f, "--json"]);
    let v: serde_json::Value = serde_json::from_str(&ok(&o)).unwrap();
    assert_eq!(v["min_trials"], 20);
    assert!(v["rows"].as_array().is_some_and(|r| !r.is_empty()), "{v}");
    // a file that is not Turtle is located
    let junk = dir.path().join("junk.ttl");
    std::fs::write(&junk, "this is { not turtle").unwrap();
    let o = asmkb(&["stats", "--episodes", junk.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).1.contains("junk.ttl:1:"), "{}", text(&o).1);
}

#[test]
fn a_served_decision_is_recorded_as_an_episode() {
    let dir = tempfile::tempdir().unwrap();
    let Some(s) = Server::start(dir.path()) else {
        return;
    };
    let mut serve = Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .args([
            "serve",
            "--bind",
            "127.0.0.1:0",
            "--record-to",
            &s.url(),
            "--cell",
            "served",
            "--home",
        ])
        .arg(home())
        .current_dir(home())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut first = String::new();
    {
        use std::io::BufRead;
        let out = serve.stdout.as_mut().unwrap();
        std::io::BufReader::new(out).read_line(&mut first).unwrap();
    }
    let port: u16 = first
        .trim()
        .rsplit(':')
        .next()
        .unwrap()
        .parse()
        .expect("the bound port");
    let mission = std::fs::read_to_string(home().join("examples/paper-example.yaml")).unwrap();
    let (st, body) = http("POST", port, "/missions", "application/yaml", &mission).unwrap();
    assert_eq!(st, 201, "{body}");
    let report = r#"{"node": {"path": "", "id": "Grasp", "ports": {"part": "pB"}}, "done": []}"#;
    let (st, body) = http(
        "POST",
        port,
        "/missions/m1/failures",
        "application/json",
        report,
    )
    .unwrap();
    let _ = serve.kill();
    let _ = serve.wait();
    assert_eq!(st, 200, "{body}");
    assert!(body.contains("retryGrasp"), "{body}");
    let rows = s.select("SELECT ?r ?o WHERE { GRAPH ?g { ?e <https://w3id.org/asmkb/episode#command> \"serve\" ; <https://w3id.org/asmkb/episode#cell> \"served\" ; <https://w3id.org/asmkb/episode#decision> ?d . ?d <https://w3id.org/asmkb/episode#repair> ?r ; <https://w3id.org/asmkb/episode#outcome> ?o } }");
    assert_eq!(rows.len(), 1, "{rows:?}");
    assert_eq!(
        rows[0]["r"]["value"],
        "https://w3id.org/asmkb/kb#retryGrasp"
    );
    assert_eq!(rows[0]["o"]["value"], "resume");
}
