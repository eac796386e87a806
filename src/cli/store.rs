//! The store's commands and flags: `asmkb kb push`, `asmkb stats`, and the episode
//! flags of `run`, `eval` and `serve` (`--record-to`, `--cell`, `--episodes`); see
//! docs/STORE.md.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use clap::Args;

use super::{Failure, KbArgs, RuleArgs};
use crate::diag::Diagnostic;
use crate::episodes::stats::{self, Learning};
use crate::episodes::{self, Context, Recorder};
use crate::store::Endpoint;
use crate::workspace::Pipeline;

/// The episode flags of `run`, `eval` and `serve`.
#[derive(Debug, Args, Clone, Default)]
pub struct EpisodeArgs {
    /// Record each episode (the mission, plan, contingencies, decisions, outcome and
    /// cost) to a SPARQL store (its query URL; writes go to `--update-endpoint`, by
    /// default the URL with `/query` -> `/update`) or appended to a Turtle file.
    #[arg(long, value_name = "URL|FILE.ttl")]
    pub record_to: Option<String>,
    /// The cell the episodes are recorded under and statistics are matched on
    /// (default: the host name).
    #[arg(long, value_name = "NAME")]
    pub cell: Option<String>,
    /// Read the statistics of past episodes from this file (or query URL) instead of
    /// the `--kb-endpoint` store; they order candidate repairs once there are enough.
    #[arg(long, value_name = "FILE.ttl|URL")]
    pub episodes: Option<String>,
}

impl EpisodeArgs {
    pub fn cell(&self) -> String {
        self.cell.clone().unwrap_or_else(episodes::default_cell)
    }
}

/// The statistics snapshot for a run: the KB's query over `--episodes`, else over the
/// first `--kb-endpoint`; none when the KB declares no query or there is no source.
pub fn learning(kb: &KbArgs, e: &EpisodeArgs, p: &Pipeline) -> Result<Learning, Failure> {
    let cell = e.cell();
    let source = e
        .episodes
        .clone()
        .or_else(|| kb.kb_endpoint.first().cloned());
    let (Some((query, _)), Some(source)) = (stats::declared_query(&p.reasoned.model), source)
    else {
        return Ok(Learning {
            rows: Vec::new(),
            cell,
            source: String::new(),
        });
    };
    let (rows, shown) = read_stats(&source, &query, kb.max_file_size)?;
    Ok(Learning {
        rows,
        cell,
        source: shown,
    })
}

/// `serve`'s statistics snapshot (read now, once) and decision recorder: a failed
/// write is reported on stderr and the server goes on (the executor's decision is
/// not held back by the record).
#[allow(clippy::type_complexity)]
pub fn serve_hooks(
    kb: &KbArgs,
    e: &EpisodeArgs,
    ws: &crate::workspace::Workspace,
) -> Result<(Option<Arc<Learning>>, Option<crate::serve::DecisionHook>), Failure> {
    let wants_stats = e.episodes.is_some() || !kb.kb_endpoint.is_empty();
    if !wants_stats && e.record_to.is_none() {
        return Ok((None, None));
    }
    let r = ws.reason(None)?;
    let cell = e.cell();
    let learning = match (
        stats::declared_query(&r.model),
        e.episodes
            .clone()
            .or_else(|| kb.kb_endpoint.first().cloned()),
    ) {
        (Some((query, _)), Some(source)) => {
            let (rows, shown) = read_stats(&source, &query, kb.max_file_size)?;
            Some(Arc::new(Learning {
                rows,
                cell: cell.clone(),
                source: shown,
            }))
        }
        _ => Some(Arc::new(Learning {
            rows: Vec::new(),
            cell: cell.clone(),
            source: String::new(),
        })),
    };
    let hook = match &e.record_to {
        None => None,
        Some(target) => {
            let recorder = Arc::new(Recorder::open(target, kb.update_endpoint.as_deref())?);
            let mut kinds = std::collections::BTreeMap::new();
            let name = crate::rules::Pred::iri(&crate::vocab::asm("faultName"));
            for row in r.model.facts(&name) {
                if let (crate::rules::Term::Iri(k), crate::rules::Term::Str(n)) = (&row[0], &row[1])
                {
                    kinds.insert(n.to_string(), k.to_string());
                }
            }
            Some(crate::serve::DecisionHook(Arc::new(
                move |s: &episodes::Served| {
                    let ep = episodes::served_episode(s, &cell, &kinds);
                    if let Err(d) = recorder.record(&ep) {
                        eprintln!(
                            "asmkb serve: the decision on mission `{}` was sent but not recorded: {d}",
                            s.mission
                        );
                    }
                },
            )))
        }
    };
    Ok((learning, hook))
}

/// Runs the statistics query over a file or an endpoint: (rows, the source as shown).
fn read_stats(
    source: &str,
    query: &str,
    max_bytes: u64,
) -> Result<(Vec<stats::RepairStat>, String), Failure> {
    if source.contains("://") {
        let ep = Endpoint::new(source, "--episodes")?;
        let rows = ep.select_rows(query)?;
        let shown = ep.shown().to_string();
        return Ok((stats::from_rows(rows, &shown)?, shown));
    }
    let path = Path::new(source);
    let file = crate::kb::exchange::EpisodeFile::load(path, max_bytes).map_err(Failure::Invalid)?;
    let rows = file
        .select_rows(query)
        .map_err(|e| Failure::Invalid(vec![Diagnostic::from(&e)]))?;
    Ok((stats::from_rows(rows, source)?, source.to_string()))
}

/// Where the episodes of a command go, and what it needs to write them.
pub struct Recording {
    recorder: Recorder,
    ctx: Context,
    kinds: std::collections::BTreeMap<String, String>,
    /// The first failed write; once a write failed, no more are tried.
    failed: Mutex<Option<(Diagnostic, usize)>>,
    written: std::sync::atomic::AtomicUsize,
}

impl Recording {
    /// `--record-to`, if given, for `command` over pipeline `p`.
    pub fn open(
        kb: &KbArgs,
        e: &EpisodeArgs,
        p: &Pipeline,
        command: &'static str,
        kinds: std::collections::BTreeMap<String, String>,
    ) -> Result<Option<Arc<Recording>>, Failure> {
        let Some(target) = &e.record_to else {
            return Ok(None);
        };
        let recorder = Recorder::open(target, kb.update_endpoint.as_deref())?;
        let info = p.reasoned.kb.mission();
        let plan = p
            .mission_plan
            .steps
            .iter()
            .map(|s| {
                s.attachments
                    .iter()
                    .map(|a| a.to_string())
                    .collect::<Vec<_>>()
                    .join("+")
            })
            .collect::<Vec<_>>()
            .join(" -> ");
        let ctx = Context {
            cell: e.cell(),
            mission_graph: info.map(|m| m.graph.clone()).unwrap_or_default(),
            plan,
            part_types: info
                .map(|m| m.parts.iter().cloned().collect())
                .unwrap_or_default(),
            command,
            arm: None,
            trial: None,
            seed: None,
        };
        Ok(Some(Arc::new(Recording {
            recorder,
            ctx,
            kinds,
            failed: Mutex::new(None),
            written: Default::default(),
        })))
    }

    /// Records one run; after a failed write, counts the episode as not recorded.
    pub fn record(
        &self,
        report: &crate::contingency::engine::RunReport,
        started: std::time::SystemTime,
        ended: std::time::SystemTime,
        trial: Option<(&str, usize, u64)>,
    ) -> bool {
        let mut failed = self.failed.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((_, lost)) = failed.as_mut() {
            *lost += 1;
            return false;
        }
        drop(failed);
        let mut ctx = self.ctx.clone();
        if let Some((arm, i, seed)) = trial {
            ctx.arm = Some(arm.to_string());
            ctx.trial = Some(i);
            ctx.seed = Some(seed);
        }
        let ep = episodes::episode(report, &ctx, started, ended, &self.kinds);
        match self.recorder.record(&ep) {
            Ok(()) => {
                self.written
                    .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                true
            }
            Err(d) => {
                let mut failed = self.failed.lock().unwrap_or_else(|e| e.into_inner());
                match failed.as_mut() {
                    Some((_, lost)) => *lost += 1,
                    None => *failed = Some((d, 1)),
                }
                false
            }
        }
    }

    /// The outcome: `Ok` with the number written, or the failure (the first failed
    /// write, how many were written before and how many were not).
    pub fn finish(&self) -> Result<usize, Failure> {
        let written = self.written.load(std::sync::atomic::Ordering::Relaxed);
        let failed = self.failed.lock().unwrap_or_else(|e| e.into_inner());
        match &*failed {
            None => Ok(written),
            Some((d, lost)) => {
                let mut d = d.clone();
                d.message = format!(
                    "{}; {} recorded before it are kept, {} not recorded",
                    d.message,
                    crate::diag::count(written, "episode"),
                    crate::diag::count(*lost, "episode")
                );
                let before = d.hint.clone().map(|h| format!("{h}; ")).unwrap_or_default();
                Err(Failure::Invalid(vec![d.hint(format!(
                    "{before}{} stopped accepting writes; nothing was half-written (one update or append per episode)",
                    self.recorder.shown()
                ))]))
            }
        }
    }
}

/// `asmkb kb push`'s flags.
#[derive(Debug, Args, Clone)]
pub struct PushArgs {
    /// The store's SPARQL query URL (e.g. `http://127.0.0.1:7878/query`).
    #[arg(long, value_name = "URL")]
    pub kb_endpoint: String,
    /// Where the updates go (default: the query URL with `/query` -> `/update`).
    #[arg(long, value_name = "URL")]
    pub update_endpoint: Option<String>,
    /// The graph IRI of the one FILE given (default: a content hash).
    #[arg(long, value_name = "IRI")]
    pub graph: Option<String>,
    /// Also run the rules over the shipped KB and the files and write the inferred
    /// graph (`<https://w3id.org/asmkb/graph/inferred>`).
    #[arg(long)]
    pub write_inferred: bool,
    /// Folder holding the shipped ontology/, kb/ and rules/.
    #[arg(long, value_name = "DIR")]
    pub home: Option<PathBuf>,
    /// Refuse input files larger than this many bytes.
    #[arg(long, value_name = "BYTES", default_value_t = crate::kb::DEFAULT_MAX_FILE_SIZE)]
    pub max_file_size: u64,
    /// Turtle files to upload (default: the shipped ontology/ and kb/).
    pub files: Vec<PathBuf>,
    /// JSON output: {"endpoint", "graphs": [{"graph", "file", "triples"}]}.
    #[arg(long)]
    pub json: bool,
}

/// `asmkb kb push`: one named graph per file, replaced whole in one update each.
pub fn cmd_push(a: &PushArgs) -> Result<(), Failure> {
    let query = Endpoint::new(&a.kb_endpoint, "--kb-endpoint")?;
    let update = match &a.update_endpoint {
        Some(u) => Endpoint::new(u, "--update-endpoint")?,
        None => query.default_update().ok_or_else(|| {
            Diagnostic::error("usage", format!("--kb-endpoint {}: no update endpoint", query.shown()))
                .hint("the URL does not end in /query: give the store's update URL with --update-endpoint URL")
        })?,
    };
    let home = crate::workspace::resolve_home(a.home.as_deref());
    // (file, as shown, graph IRI)
    let mut files: Vec<(PathBuf, String, String)> = Vec::new();
    if a.files.is_empty() {
        if a.graph.is_some() {
            return Err(Diagnostic::error(
                "usage",
                "--graph names the graph of one FILE; none is given",
            )
            .hint("the shipped files are named by their path: omit --graph")
            .into());
        }
        for dir in ["ontology", "kb"] {
            for f in crate::kb::load::rdf_files(&home.join(dir))
                .map_err(|d| Failure::Invalid(vec![d]))?
            {
                let rel = f
                    .strip_prefix(&home)
                    .map(|r| r.display().to_string())
                    .unwrap_or_else(|_| f.display().to_string());
                let g = crate::kb::shipped_graph(&rel);
                files.push((f, rel, g));
            }
        }
    } else {
        if a.graph.is_some() && a.files.len() > 1 {
            return Err(Diagnostic::error(
                "usage",
                format!("--graph names one graph, but {} files are given", a.files.len()),
            )
            .hint("push the files one at a time with --graph, or omit it (each is named by its content hash)")
            .into());
        }
        for f in &a.files {
            let shown = f.display().to_string();
            let g = match &a.graph {
                Some(g) => {
                    if crate::store::iri_ref(g).is_none() {
                        return Err(Diagnostic::error(
                            "usage",
                            format!("--graph `{}` is not an IRI", crate::diag::escape(g)),
                        )
                        .hint(
                            "give an absolute IRI, e.g. --graph https://example.org/graph/my-parts",
                        )
                        .into());
                    }
                    g.clone()
                }
                None => {
                    let bytes = crate::kb::load::read_bounded(f, &shown, a.max_file_size)
                        .map_err(|d| Failure::Invalid(vec![d]))?;
                    content_graph(&bytes)
                }
            };
            files.push((f.clone(), shown, g));
        }
    }
    // parse everything first: a syntax error pushes nothing
    let mut bodies = Vec::new();
    let mut errors = Vec::new();
    for (f, shown, g) in &files {
        match crate::kb::exchange::file_to_ntriples(f, shown, g, a.max_file_size) {
            Ok(b) => bodies.push(b),
            Err(d) => errors.extend(d),
        }
    }
    if !errors.is_empty() {
        return Err(Failure::Invalid(errors));
    }
    let mut pushed = Vec::new();
    for ((_, shown, g), (text, n)) in files.iter().zip(bodies) {
        update.update(&replace_graph(g, &text))?;
        pushed.push((g.clone(), shown.clone(), n));
    }
    if a.write_inferred {
        let user: Vec<PathBuf> = a.files.clone();
        let ws = crate::workspace::Workspace::new(
            crate::workspace::KbSettings {
                kb: user,
                max_file_size: a.max_file_size,
                ..crate::workspace::KbSettings::shipped(&home)
            },
            Default::default(),
        );
        let r = ws.reason(None)?;
        super::report(&r.warnings);
        let (text, n) =
            r.kb.graph_ntriples(crate::vocab::INFERRED_GRAPH)
                .map_err(|e| Failure::Internal(e.to_string()))?;
        update.update(&replace_graph(crate::vocab::INFERRED_GRAPH, &text))?;
        pushed.push((
            crate::vocab::INFERRED_GRAPH.to_string(),
            "<inferred>".into(),
            n,
        ));
    }
    if a.json {
        super::json_to_stdout(&serde_json::json!({
            "endpoint": update.shown(),
            "graphs": pushed.iter().map(|(g, f, n)| serde_json::json!({"graph": g, "file": f, "triples": n})).collect::<Vec<_>>(),
        }))?;
    } else {
        let mut s = String::new();
        for (g, f, n) in &pushed {
            s += &format!("pushed {f}: {n} triples -> <{g}>\n");
        }
        s += &format!(
            "{} pushed to {}\n",
            crate::diag::count(pushed.len(), "graph"),
            update.shown()
        );
        super::to_stdout(|w| w.write_all(s.as_bytes()))?;
    }
    Ok(())
}

/// A user file's graph IRI: its content's SHA-256 (the same on every machine).
fn content_graph(bytes: &[u8]) -> String {
    use sha2::Digest;
    let digest = sha2::Sha256::digest(bytes);
    let hex: String = digest.iter().take(16).map(|b| format!("{b:02x}")).collect();
    format!("{}user/sha256-{hex}", crate::vocab::SHIPPED_GRAPH_BASE)
}

/// One update that replaces a graph's content (atomic in a SPARQL 1.1 store).
fn replace_graph(graph: &str, ntriples: &str) -> String {
    format!("DROP SILENT GRAPH <{graph}> ;\nINSERT DATA {{ GRAPH <{graph}> {{\n{ntriples}}} }}")
}

/// `asmkb stats`: the KB's statistics query over a store or an episodes file.
pub fn cmd_stats(
    kb: &KbArgs,
    rules: &RuleArgs,
    episodes: Option<&str>,
    json: bool,
) -> Result<(), Failure> {
    let ws = super::workspace(kb, rules)?;
    let r = ws.reason(None)?;
    super::report(&r.warnings);
    let Some((query, min)) = stats::declared_query(&r.model) else {
        return Err(Diagnostic::error(
            "no-statistics-query",
            "the KB declares no asm:StatisticsQuery",
        )
        .hint("load the shipped kb/learning.ttl (omit --no-kb) or declare one in your --kb file")
        .into());
    };
    let Some(source) = episodes
        .map(str::to_string)
        .or_else(|| kb.kb_endpoint.first().cloned())
    else {
        return Err(Diagnostic::error("usage", "no episodes to read")
            .hint(
                "give --kb-endpoint URL (a store episodes were recorded to) or --episodes FILE.ttl",
            )
            .into());
    };
    let (rows, shown) = read_stats(&source, &query, kb.max_file_size)?;
    if json {
        super::json_to_stdout(&stats::to_json(&rows, min, &shown))?;
    } else {
        let text = stats::to_text(&rows, min);
        super::to_stdout(|w| w.write_all(text.as_bytes()))?;
    }
    Ok(())
}
