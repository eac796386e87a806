//! Episodes as RDF: what a run did (mission, plan, each contingency and decision, the
//! outcome and its cost, with timestamps), recorded to a SPARQL store or a Turtle file
//! (`--record-to URL|FILE.ttl`), and the statistics the KB's query computes from them,
//! which the contingency rules read to order candidate repairs (docs/STORE.md).
//!
//! The vocabulary (`ep:`, modelled on PROV-O) is `ontology/episodes.ttl`, documented in
//! docs/VOCABULARY.md. An episode is written as N-Triples built here from IRIs this
//! module mints (under [`vocab::EPISODE_BASE`], unique per process, time and counter,
//! so two recorders never clash) and escaped literals. One episode is one write: one
//! SPARQL `INSERT DATA` into the episode's own named graph, or one append to the file
//! (a single `write` on a file opened for appending, then `fsync`). A failed write is
//! returned to the caller, which reports it; earlier episodes are untouched.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::contingency::engine::RunReport;
use crate::diag::Diagnostic;
use crate::store::Endpoint;
use crate::vocab;

/// The episode vocabulary's namespace (`ep:`).
pub const EP: &str = "https://w3id.org/asmkb/episode#";
const PROV: &str = "http://www.w3.org/ns/prov#";
const XSD_INT: &str = "http://www.w3.org/2001/XMLSchema#integer";
const XSD_DEC: &str = "http://www.w3.org/2001/XMLSchema#decimal";
const XSD_BOOL: &str = "http://www.w3.org/2001/XMLSchema#boolean";
const XSD_TIME: &str = "http://www.w3.org/2001/XMLSchema#dateTime";

/// What an episode records besides the run's report.
#[derive(Debug, Clone)]
pub struct Context {
    /// `--cell NAME`.
    pub cell: String,
    /// The mission's named graph IRI (what the episode `prov:used`).
    pub mission_graph: String,
    /// The plan as one line (`pC+pD -> +pB -> +pA`).
    pub plan: String,
    /// Part id -> its type's IRI.
    pub part_types: BTreeMap<String, String>,
    /// `run`, `eval` or `serve`.
    pub command: &'static str,
    /// eval's arm, trial and seed; run's seed.
    pub arm: Option<String>,
    pub trial: Option<usize>,
    pub seed: Option<u64>,
}

/// The cell's default name: the host name (`$HOSTNAME`, `/etc/hostname`), else `cell`.
pub fn default_cell() -> String {
    let from_env = std::env::var("HOSTNAME").ok();
    let from_file = || {
        std::fs::read_to_string("/etc/hostname")
            .ok()
            .map(|s| s.trim().to_string())
    };
    from_env
        .or_else(from_file)
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "cell".to_string())
}

/// A cell name as it may appear in an IRI path segment.
fn slug(s: &str) -> String {
    let out: String = s
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .take(64)
        .collect();
    if out.is_empty() { "cell".into() } else { out }
}

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// A fresh episode IRI: the cell, the time in nanoseconds, the process id and a
/// counter (two processes, or two threads, never mint the same one).
pub fn mint_episode_iri(cell: &str) -> String {
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    format!(
        "{}{}/{nanos}-{}-{n}",
        vocab::EPISODE_BASE,
        slug(cell),
        std::process::id()
    )
}

/// `t` as an `xsd:dateTime` in UTC (`2026-12-20T23:05:00.123Z`).
pub fn date_time(t: SystemTime) -> String {
    let d = t.duration_since(UNIX_EPOCH).unwrap_or_default();
    let secs = d.as_secs() as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // civil from days (Howard Hinnant's algorithm)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = if month <= 2 { y + 1 } else { y };
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{:03}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60,
        d.subsec_millis()
    )
}

/// A string as an N-Triples literal's content.
fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '\\' => out.push_str("\\\\"),
            '"' => out.push_str("\\\""),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if c.is_control() => out.push_str(&format!("\\u{:04X}", c as u32)),
            c => out.push(c),
        }
    }
    out
}

/// An IRI made of parts that may hold anything: unsafe characters percent-encoded.
fn safe_iri(s: &str) -> String {
    let mut out = String::new();
    for c in s.chars() {
        if c.is_control() || c == ' ' || "<>\"{}|^`\\".contains(c) {
            for b in c.to_string().bytes() {
                out.push_str(&format!("%{b:02X}"));
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// A term of the episode vocabulary.
fn ep(local: &str) -> String {
    format!("{EP}{local}")
}

/// A term of W3C PROV-O.
fn prov(local: &str) -> String {
    format!("{PROV}{local}")
}

/// N-Triples under construction.
struct Nt(String);

impl Nt {
    fn iri(&mut self, s: &str, p: &str, o: &str) {
        self.0 += &format!("<{}> <{p}> <{}> .\n", safe_iri(s), safe_iri(o));
    }
    fn str(&mut self, s: &str, p: &str, o: &str) {
        self.0 += &format!("<{}> <{p}> \"{}\" .\n", safe_iri(s), escape(o));
    }
    fn typed(&mut self, s: &str, p: &str, o: impl std::fmt::Display, dt: &str) {
        self.0 += &format!("<{}> <{p}> \"{o}\"^^<{dt}> .\n", safe_iri(s),);
    }

    /// The contingency `cont`, an entity episode `e` generated.
    fn contingency(&mut self, e: &str, cont: &str) {
        self.iri(cont, vocab::RDF_TYPE, &ep("Contingency"));
        self.iri(cont, vocab::RDF_TYPE, &prov("Entity"));
        self.iri(cont, &prov("wasGeneratedBy"), e);
        self.iri(e, &ep("contingency"), cont);
    }

    /// The part a contingency is about, with its type where the mission gives one.
    fn part(&mut self, cont: &str, part: &str, types: &BTreeMap<String, String>) {
        self.str(cont, &ep("part"), part);
        if let Some(t) = types.get(part) {
            self.iri(cont, &ep("partType"), t);
        }
    }

    /// The decision `dec` number `index` of episode `e`: an activity that used `cont`.
    fn decision(&mut self, e: &str, cont: &str, dec: &str, index: usize) {
        self.iri(dec, vocab::RDF_TYPE, &ep("Decision"));
        self.iri(dec, vocab::RDF_TYPE, &prov("Activity"));
        self.iri(dec, &prov("used"), cont);
        self.iri(dec, &prov("wasInformedBy"), e);
        self.iri(e, &ep("decision"), dec);
        self.iri(dec, &ep("contingencyOf"), cont);
        self.typed(dec, &ep("index"), index, XSD_INT);
    }
}

/// The IRI of a contingency kind from a fault's name (`grasp-failed` ->
/// `asm:graspFailed`), as the KB names them.
fn kind_iri(name: &str) -> String {
    let mut out = String::new();
    let mut up = false;
    for c in name.chars() {
        if c == '-' || c == '_' {
            up = true;
        } else if up {
            out.extend(c.to_uppercase());
            up = false;
        } else {
            out.push(c);
        }
    }
    vocab::asm(&out)
}

/// One recorded episode: its IRI (also its graph's) and its N-Triples.
#[derive(Debug, Clone)]
pub struct Episode {
    pub iri: String,
    pub ntriples: String,
    pub triples: usize,
}

/// The episode of one run.
pub fn episode(
    report: &RunReport,
    ctx: &Context,
    started: SystemTime,
    ended: SystemTime,
    kinds: &BTreeMap<String, String>,
) -> Episode {
    let e = mint_episode_iri(&ctx.cell);
    let mut nt = Nt(String::new());
    nt.iri(&e, vocab::RDF_TYPE, &ep("Episode"));
    nt.iri(&e, vocab::RDF_TYPE, &prov("Activity"));
    nt.str(&e, &ep("cell"), &ctx.cell);
    nt.str(&e, &ep("mission"), &report.mission);
    nt.iri(&e, &prov("used"), &ctx.mission_graph);
    nt.str(&e, &ep("plan"), &ctx.plan);
    nt.str(&e, &ep("command"), ctx.command);
    if let Some(a) = &ctx.arm {
        nt.str(&e, &ep("arm"), a);
    }
    if let Some(t) = ctx.trial {
        nt.typed(&e, &ep("trial"), t, XSD_INT);
    }
    if let Some(s) = ctx.seed {
        nt.typed(&e, &ep("seed"), s, XSD_INT);
    }
    nt.typed(&e, &prov("startedAtTime"), date_time(started), XSD_TIME);
    nt.typed(&e, &prov("endedAtTime"), date_time(ended), XSD_TIME);
    let secs = ended
        .duration_since(started)
        .unwrap_or_default()
        .as_secs_f64();
    nt.typed(&e, &ep("durationSeconds"), format!("{secs:.6}"), XSD_DEC);
    nt.str(&e, &ep("status"), &report.status);
    nt.typed(&e, &ep("goalReached"), report.goal_reached, XSD_BOOL);
    nt.typed(&e, &ep("actions"), report.actions, XSD_INT);
    nt.typed(&e, &ep("ticks"), report.ticks, XSD_INT);
    nt.typed(&e, &ep("replans"), report.replans, XSD_INT);
    if let Some(r) = &report.stop_reason {
        nt.str(&e, &ep("stopReason"), r);
    }
    for (i, c) in report.contingencies.iter().enumerate() {
        let cont = format!("{e}/contingency/{}", c.contingency);
        let dec = format!("{e}/decision/{i}");
        // the contingency (once, though it may have several decisions)
        nt.contingency(&e, &cont);
        let kind = kinds
            .get(&c.name)
            .cloned()
            .unwrap_or_else(|| kind_iri(&c.name));
        nt.iri(&cont, &ep("kind"), &kind);
        nt.str(&cont, &ep("fault"), &c.name);
        nt.str(&cont, &ep("node"), &c.node);
        nt.iri(&cont, &ep("symptom"), &vocab::asm(c.symptom.local_name()));
        if let Some(p) = &c.part {
            nt.part(&cont, p, &ctx.part_types);
        }
        for a in &c.attachments {
            nt.str(&cont, &ep("attachment"), a);
        }
        let d = &c.decision;
        nt.str(&cont, &ep("level"), &d.level);
        if let Some(o) = &d.order {
            nt.str(&cont, &ep("order"), o);
        }
        if let Some(x) = &d.axis {
            nt.str(&cont, &ep("axis"), x);
        }
        // the decision: an activity that used the contingency
        nt.decision(&e, &cont, &dec, i);
        if let Some(r) = &d.repair {
            nt.iri(&dec, &ep("repair"), &format!("{}{r}", vocab::KB));
        }
        if let Some(r) = d.rung {
            nt.typed(&dec, &ep("rung"), r, XSD_INT);
        }
        nt.str(&dec, &ep("outcome"), &c.outcome);
        nt.typed(&dec, &ep("observations"), c.observations, XSD_INT);
        if let Some(a) = &c.applied {
            nt.str(&dec, &ep("applied"), a);
        }
        nt.str(&dec, &ep("proofSummary"), &proof_summary(d));
    }
    let triples = nt.0.lines().count();
    Episode {
        iri: e,
        ntriples: nt.0,
        triples,
    }
}

/// One decision `asmkb serve` sent (its answer to a failure report, docs/SERVICE.md).
#[derive(Debug, Clone)]
pub struct Served {
    pub mission: String,
    pub mission_graph: String,
    /// Part id -> its type's IRI.
    pub part_types: BTreeMap<String, String>,
    pub answer: serde_json::Value,
    pub started: SystemTime,
    pub ended: SystemTime,
}

/// The episode of one served decision: the server does not see what the executor
/// makes of it, so it has no cost (`ep:actions`) and its outcome is the action sent
/// (`resume`, `replace-tree`, `stop`): recorded for the audit trail, not counted by
/// the statistics query (which reads episodes with `ep:actions`).
pub fn served_episode(s: &Served, cell: &str, kinds: &BTreeMap<String, String>) -> Episode {
    let e = mint_episode_iri(cell);
    let a = &s.answer;
    let text = |v: &serde_json::Value| v.as_str().map(str::to_string);
    let mut nt = Nt(String::new());
    nt.iri(&e, vocab::RDF_TYPE, &ep("Episode"));
    nt.iri(&e, vocab::RDF_TYPE, &prov("Activity"));
    nt.str(&e, &ep("cell"), cell);
    nt.str(&e, &ep("mission"), &s.mission);
    nt.iri(&e, &prov("used"), &s.mission_graph);
    nt.str(&e, &ep("command"), "serve");
    nt.typed(&e, &prov("startedAtTime"), date_time(s.started), XSD_TIME);
    nt.typed(&e, &prov("endedAtTime"), date_time(s.ended), XSD_TIME);
    let action = text(&a["action"]).unwrap_or_else(|| "none".into());
    nt.str(&e, &ep("status"), &action.to_uppercase());
    let cont = format!("{e}/contingency/0");
    let dec = format!("{e}/decision/0");
    nt.contingency(&e, &cont);
    let c = &a["contingency"];
    if let Some(k) = text(&c["kind"]) {
        let kind = kinds.get(&k).cloned().unwrap_or_else(|| kind_iri(&k));
        nt.iri(&cont, &ep("kind"), &kind);
        nt.str(&cont, &ep("fault"), &k);
    }
    for key in ["level", "order", "axis"] {
        if let Some(v) = text(&c[key]) {
            nt.str(&cont, &ep(key), &v);
        }
    }
    if let Some(p) = text(&a["node"]["path"]) {
        nt.str(&cont, &ep("node"), &p);
    }
    if let Some(p) = text(&a["node"]["ports"]["part"]) {
        nt.part(&cont, &p, &s.part_types);
    }
    nt.decision(&e, &cont, &dec, 0);
    if let Some(r) = text(&a["repair"]["name"]) {
        nt.iri(&dec, &ep("repair"), &format!("{}{r}", vocab::KB));
    }
    if let Some(r) = a["repair"]["rung"].as_u64() {
        nt.typed(&dec, &ep("rung"), r, XSD_INT);
    }
    nt.str(&dec, &ep("outcome"), &action);
    if let Some(r) = text(&a["reason"]) {
        nt.str(&dec, &ep("proofSummary"), &r);
    }
    let triples = nt.0.lines().count();
    Episode {
        iri: e,
        ntriples: nt.0,
        triples,
    }
}

/// One line saying why the repair was chosen: its rung and cost rule, and the
/// repairs set aside.
fn proof_summary(d: &crate::contingency::Decision) -> String {
    let mut s = match (&d.repair, d.rung) {
        (Some(r), Some(g)) => format!("{r} on rung {g}"),
        (Some(r), None) => r.clone(),
        (None, _) => "no repair applies".into(),
    };
    for (r, why) in &d.rejected {
        s += &format!("; not {r}: {why}");
    }
    s
}

/// Where episodes go.
#[derive(Debug)]
pub enum Recorder {
    /// A Turtle file, appended to.
    File(PathBuf),
    /// A SPARQL update endpoint.
    Store(Endpoint),
}

impl Recorder {
    /// `--record-to TARGET`: an `http://` URL (a query endpoint; the update endpoint is
    /// `update`, else the URL's `/query` -> `/update`), or a file.
    pub fn open(target: &str, update: Option<&str>) -> Result<Recorder, Diagnostic> {
        if target.contains("://") {
            let q = Endpoint::new(target, "--record-to")?;
            let u = match update {
                Some(u) => Endpoint::new(u, "--update-endpoint")?,
                None => q.default_update().ok_or_else(|| {
                    Diagnostic::error(
                        "usage",
                        format!("--record-to {}: no update endpoint", q.shown()),
                    )
                    .hint("the URL does not end in /query: give the store's update URL with --update-endpoint URL")
                })?,
            };
            return Ok(Recorder::Store(u));
        }
        let path = PathBuf::from(target);
        if path.is_dir() {
            return Err(Diagnostic::error(
                "usage",
                format!("--record-to {}: a folder, not a file", path.display()),
            )
            .hint("give a file, e.g. --record-to episodes.ttl"));
        }
        Ok(Recorder::File(path))
    }

    /// Writes one episode whole (one update, or one append); the error names the
    /// target and what failed.
    pub fn record(&self, e: &Episode) -> Result<(), Diagnostic> {
        match self {
            Recorder::Store(ep) => ep.update(&format!(
                "INSERT DATA {{ GRAPH <{}> {{\n{}}} }}",
                e.iri, e.ntriples
            )),
            Recorder::File(path) => {
                let mut text = format!("# episode <{}>\n", e.iri);
                text += &e.ntriples;
                let mut f = std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(path)
                    .map_err(|err| file_error(path, &err))?;
                f.write_all(text.as_bytes())
                    .and_then(|_| f.sync_data())
                    .map_err(|err| file_error(path, &err))
            }
        }
    }

    /// The target as messages name it.
    pub fn shown(&self) -> String {
        match self {
            Recorder::File(p) => p.display().to_string(),
            Recorder::Store(e) => e.shown().to_string(),
        }
    }
}

fn file_error(path: &std::path::Path, e: &std::io::Error) -> Diagnostic {
    Diagnostic::error(
        "io",
        format!("cannot record the episode to {}: {e}", path.display()),
    )
    .hint("check that the folder exists and is writable")
}

pub mod stats;

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn date_times_are_utc_xsd() {
        assert_eq!(date_time(UNIX_EPOCH), "1970-01-01T00:00:00.000Z");
        let t = UNIX_EPOCH + Duration::from_millis(1_766_271_900_123);
        assert_eq!(date_time(t), "2025-12-20T23:05:00.123Z");
        // a leap day
        let t = UNIX_EPOCH + Duration::from_secs(951_782_400);
        assert_eq!(date_time(t), "2000-02-29T00:00:00.000Z");
    }

    #[test]
    fn literals_and_iris_are_escaped() {
        assert_eq!(escape("a\"b\\c\nd"), "a\\\"b\\\\c\\nd");
        assert_eq!(safe_iri("x y<z>"), "x%20y%3Cz%3E");
        assert_eq!(slug("cell 7/a"), "cell_7_a");
        assert_eq!(kind_iri("grasp-failed"), vocab::asm("graspFailed"));
    }

    #[test]
    fn minted_iris_differ() {
        let a = mint_episode_iri("c");
        let b = mint_episode_iri("c");
        assert_ne!(a, b);
        assert!(a.starts_with(&format!("{}c/", vocab::EPISODE_BASE)), "{a}");
    }
}
