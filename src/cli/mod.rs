//! The command line: flags are parsed once into typed settings, each command calls the
//! pipeline stages, and every error becomes diagnostics and an exit code.
//!
//! Exit codes: 0 success; 1 invalid input (diagnostics were printed); 2 usage error;
//! 3 a resource limit was reached; 4 an internal or I/O error.
//!
//! # Internals
//!
//! clap derive definitions (doc comments are the help text), exit codes (0 ok, 1
//! invalid input, 2 usage, 3 limit, 4 internal), diagnostics printed sorted and all at
//! once. `cli::reason` runs KB + rules (`infer`, `skills`, `explain`); `cli::plan` the
//! mission planner and its rule-based contingency classification; `cli::execute` the
//! pipeline to tasks, trees and simulated runs; `cli::contingency` runs with injected
//! faults, journals and Monte Carlo evaluation; `cli::bench` times every stage on
//! generated missions; `cli::bench_report` (`asmkb bench-report`) turns criterion's
//! results of `benches/scale.rs` into a table, the growth exponents and one log-log SVG
//! chart per stage. `cli::flags` holds the value parsers of the numeric flags (a value
//! out of range is a usage error, exit 2, with the range). Files are written through a
//! temporary file and a rename (`write_atomically`, over `fsio::write_file`). Large
//! outputs go to standard output as they are formatted (`to_stdout`, `json_to_stdout`
//! over the renderers' `Display`/`Serialize` views, e.g. `MissionPlan::text` and
//! `::json`): every step of a plan's JSON lists its whole subassembly, so a one-product
//! plan's JSON grows with the square of its size and is never built as one string or
//! `Value` (the text plan names subassemblies and grows linearly).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};

use crate::diag::{self, Diagnostic};
use crate::kb::{KnowledgeBase, Summary};
use crate::mission;
use crate::workspace::{KbSettings, PlanLimits, Workspace};

mod bench;
mod bench_report;
mod contingency;
mod demo;
mod execute;
mod flags;
mod geometry;
mod identity;
mod man;
mod mates;
mod plan;
mod reason;
mod store;
pub use crate::workspace::{
    Failure, MissionSource, Pipeline, Reasoned, RunReport, resolve_home, run_tree,
};
pub use reason::reason;

/// asmkb: a knowledge base and reasoning engine that plans robotic assembly and
/// repairs the plan when execution goes wrong.
#[derive(Debug, Parser)]
#[command(name = "asmkb", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// `asmkb kb ...`.
#[derive(Debug, Subcommand)]
pub enum KbCommand {
    /// Upload the shipped ontology/ and kb/ (or the given Turtle files) to a store, one
    /// named graph per file, each replaced whole: shipped files under
    /// `https://w3id.org/asmkb/graph/` + their path, others by `--graph` or a content hash.
    Push(store::PushArgs),
}

/// The help headings: a command's own flags come first, under "Options", then these
/// groups in this order (each arg names its heading, so a group never leaks onto the
/// flags declared after it).
pub const KB_HEADING: &str = "Knowledge base";
pub const RULES_HEADING: &str = "Rules";
pub const LIMITS_HEADING: &str = "Planner and tree limits";

/// Where the knowledge comes from; shared by every command that loads a KB (shown
/// under "Knowledge base" in its help).
#[derive(Debug, Args, Clone)]
pub struct KbArgs {
    /// Folder holding the shipped ontology/, kb/ and rules/ (default: $ASMKB_HOME, else
    /// the folder asmkb was built from).
    #[arg(help_heading = KB_HEADING, long, value_name = "DIR", global = true)]
    pub home: Option<PathBuf>,
    /// Add your own Turtle file or folder of files (repeatable); no code change needed
    /// to add part types, features, skills or repairs.
    #[arg(help_heading = KB_HEADING, long = "kb", value_name = "PATH")]
    pub kb: Vec<PathBuf>,
    /// Do not load the shipped ontology/ and kb/ (only the --kb files).
    #[arg(help_heading = KB_HEADING, long)]
    pub no_kb: bool,
    /// Read the KB from a SPARQL 1.1 query endpoint too (repeatable), e.g.
    /// `http://127.0.0.1:7878/query`: its named graphs (or those of `--kb-graph`),
    /// recorded episodes left out; a shipped file the store holds is read from it
    /// (docs/STORE.md). Credentials: `ASMKB_STORE_USER`/`ASMKB_STORE_PASSWORD` or
    /// ~/.netrc, never in the URL.
    #[arg(help_heading = KB_HEADING, long, value_name = "URL")]
    pub kb_endpoint: Vec<String>,
    /// With `--kb-endpoint`: read only this named graph (repeatable).
    #[arg(help_heading = KB_HEADING, long, value_name = "IRI", requires = "kb_endpoint")]
    pub kb_graph: Vec<String>,
    /// Where writes go (`kb push`, `--record-to URL`); default: the query URL with a
    /// final `/query` replaced by `/update`.
    #[arg(help_heading = KB_HEADING, long, value_name = "URL")]
    pub update_endpoint: Option<String>,
    /// Refuse input files larger than this many bytes.
    #[arg(help_heading = KB_HEADING, long, value_name = "BYTES", default_value_t = crate::kb::DEFAULT_MAX_FILE_SIZE, value_parser = flags::max_file_size)]
    pub max_file_size: u64,
    /// Refuse a mission of more YAML nodes than this, alias expansions included
    /// (default: 1,000,000 or one per byte of the file, whichever is more; aliases may
    /// expand to 1,000,000).
    #[arg(long, value_name = "N", value_parser = flags::max_yaml_nodes)]
    pub max_yaml_nodes: Option<usize>,
}

/// Which rules to run and how far (shown under "Rules"). The planner's and the tree's
/// limits travel with them in `plan`, filled from the [`PlanLimitArgs`] (or
/// [`HtnLimitArgs`]) of the commands that plan, and left at their defaults by those that
/// do not, which do not show those flags.
#[derive(Debug, Args, Clone)]
pub struct RuleArgs {
    /// Add your own rule file (repeatable), run together with the shipped rules/*.dl.
    #[arg(help_heading = RULES_HEADING, long = "rules", value_name = "FILE")]
    pub rules: Vec<PathBuf>,
    /// Stop evaluation when this many facts exist (a runaway program is an error, not
    /// an exhausted machine).
    #[arg(help_heading = RULES_HEADING, long, value_name = "N", default_value_t = crate::rules::Limits::default().max_facts, value_parser = flags::max_facts)]
    pub max_facts: usize,
    /// Stop evaluation after this many seconds.
    #[arg(help_heading = RULES_HEADING, long, value_name = "SECONDS", default_value_t = crate::rules::Limits::default().timeout.as_secs_f64(), value_parser = flags::seconds)]
    pub timeout: f64,
    /// The planner's and the tree's limits (not flags of their own here: see
    /// [`RuleArgs::with_limits`]).
    #[arg(skip)]
    pub plan: PlanLimitArgs,
}

impl RuleArgs {
    /// These rule settings with the planner's and the tree's limits of a command that
    /// plans.
    pub fn with_limits(mut self, limits: PlanLimitArgs) -> RuleArgs {
        self.plan = limits;
        self
    }

    /// These rule settings with the task planner's limits of a command that plans tasks
    /// but builds no tree (`plan --tasks`).
    pub fn with_htn_limits(mut self, htn: HtnLimitArgs) -> RuleArgs {
        self.plan.htn = htn;
        self
    }
}

pub use crate::workspace::DEFAULT_MAX_TREE_NODES;

/// How far the task planner (HTN) searches; reaching a bound is exit 3 with the flag
/// to raise it (shown under "Planner and tree limits"). The bounds that count work
/// grow with the mission unless given.
#[derive(Debug, Args, Clone)]
pub struct HtnLimitArgs {
    /// Stop the task planner (HTN) after this many expansions (methods and primitives
    /// tried, whole plan) [default: 1,000,000, or 500 per mission step when more]
    #[arg(help_heading = LIMITS_HEADING, long, value_name = "N", value_parser = flags::max_expansions)]
    pub max_expansions: Option<u64>,
    /// Stop the task planner when a step's decomposition nests deeper than this.
    #[arg(help_heading = LIMITS_HEADING, long, value_name = "N", default_value_t = crate::htn::HtnLimits::default().max_depth, value_parser = flags::max_plan_depth)]
    pub max_plan_depth: usize,
    /// Stop the task planner after this many seconds [default: 10, or 1 ms per mission
    /// step when more]
    #[arg(help_heading = LIMITS_HEADING, long, value_name = "SECONDS", value_parser = flags::seconds)]
    pub plan_timeout: Option<f64>,
}

impl Default for HtnLimitArgs {
    fn default() -> Self {
        HtnLimitArgs {
            max_expansions: None,
            max_plan_depth: crate::htn::HtnLimits::default().max_depth,
            plan_timeout: None,
        }
    }
}

/// How far the task planner searches and how large a tree may grow; reaching a bound
/// is exit 3 with the flag to raise it (shown under "Planner and tree limits").
#[derive(Debug, Args, Clone, Default)]
pub struct PlanLimitArgs {
    #[command(flatten)]
    pub htn: HtnLimitArgs,
    /// Refuse a behavior tree of more nodes than this, SubTrees expanded (synthesized
    /// by `bt` and `run`, or read with `run --tree`) [default: 1,000,000, or 16 per node
    /// of the tree as written when more]
    #[arg(help_heading = LIMITS_HEADING, long, value_name = "N", value_parser = flags::max_tree_nodes)]
    pub max_tree_nodes: Option<usize>,
}

impl PlanLimitArgs {
    /// The planner's and the tree's limits; a timeout that is not a positive number is a
    /// usage error. A bound given is fixed; one left out grows with the mission.
    pub fn limits(&self) -> Result<PlanLimits, Failure> {
        let d = PlanLimits::default();
        let mut htn = d.htn.clone();
        htn.max_depth = self.htn.max_plan_depth;
        if let Some(n) = self.htn.max_expansions {
            htn.max_expansions = n;
            htn.expansions_per_step = 0;
        }
        if let Some(t) = self.htn.plan_timeout {
            htn.timeout = crate::workspace::seconds(t, "--plan-timeout")?;
            htn.time_per_step = std::time::Duration::ZERO;
        }
        let (max_tree_nodes, tree_growth) = match self.max_tree_nodes {
            Some(n) => (n, 0),
            None => (d.max_tree_nodes, d.tree_growth),
        };
        Ok(PlanLimits {
            htn,
            max_tree_nodes,
            tree_growth,
        })
    }

    /// The tree limits alone (the planner's are not needed to check a tree).
    fn tree_limits(&self) -> PlanLimits {
        let d = PlanLimits::default();
        match self.max_tree_nodes {
            Some(n) => PlanLimits {
                max_tree_nodes: n,
                tree_growth: 0,
                ..d
            },
            None => d,
        }
    }

    /// A tree of more than `--max-tree-nodes` nodes is a limit failure (exit 3).
    pub fn check_tree(&self, doc: &crate::bt::BehaviorTreeDoc, what: &str) -> Result<(), Failure> {
        self.tree_limits().check_tree(doc, what)
    }

    /// The most nodes `run --tree` reads from an XML text of `len` bytes.
    pub fn read_limit(&self, len: usize) -> usize {
        self.tree_limits().read_limit(len)
    }
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Load the KB (and a mission), report every problem, or print a short summary.
    Check {
        #[command(flatten)]
        kb: KbArgs,
        #[command(flatten)]
        rules: RuleArgs,
        /// A mission file (YAML, the paper's Listing 1 format).
        mission: Option<PathBuf>,
        /// Print a JSON object {ok, summary, diagnostics} instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Run a SPARQL 1.1 SELECT, ASK, CONSTRUCT or DESCRIBE query over the KB.
    ///
    /// The prefixes asm:, kb:, rdf:, rdfs:, owl:, xsd: and those of the loaded Turtle
    /// files are predeclared, and m: names the loaded mission's parts and attachments
    /// (m:pA, m:a1). The rules run first when the query can see what they derive (it
    /// names a derived predicate or the inferred graph, or has a variable predicate);
    /// --reason and --no-reason decide instead. oxigraph CLI's names work too
    /// (--query-file, --results-format, srj, ttl, nt, jsonld, rdf, media types).
    Query {
        #[command(flatten)]
        kb: KbArgs,
        #[command(flatten)]
        rules: RuleArgs,
        /// A mission to load with the KB.
        #[arg(long, value_name = "FILE")]
        mission: Option<PathBuf>,
        /// The query text (or use --file, or --query TEXT).
        #[arg(required_unless_present_any = ["file", "query_text"], conflicts_with_all = ["file", "query_text"])]
        query: Option<String>,
        /// The query text, as oxigraph's CLI takes it (same as the QUERY argument).
        #[arg(long = "query", value_name = "TEXT", conflicts_with = "file")]
        query_text: Option<String>,
        /// Read the query from a file.
        #[arg(long, short = 'f', visible_alias = "query-file", value_name = "FILE")]
        file: Option<PathBuf>,
        /// Output format: table, json (srj), xml (srx), csv, tsv for SELECT and ASK;
        /// table (Turtle), ttl, nt, jsonld (json), rdf (xml) for CONSTRUCT and DESCRIBE;
        /// or a media type (text/turtle, application/sparql-results+json, ...).
        #[arg(long, visible_alias = "results-format", value_name = "FORMAT", default_value = "table", value_parser = flags::query_format)]
        format: crate::kb::QueryFormat,
        /// JSON output: --format json (SPARQL results JSON; JSON-LD for a graph).
        #[arg(long, conflicts_with = "format")]
        json: bool,
        /// Run the rules before the query, whatever it names.
        #[arg(long, conflicts_with = "no_reason")]
        reason: bool,
        /// Query the loaded files without running the rules (nothing inferred).
        #[arg(long)]
        no_reason: bool,
        /// Stop the query after this many seconds (exit 3).
        #[arg(long, value_name = "SECONDS", default_value_t = 60.0, value_parser = flags::seconds)]
        query_timeout: f64,
        /// Stop the query after this many results (rows or triples; exit 3).
        #[arg(long, value_name = "N", default_value_t = 1_000_000, value_parser = flags::max_rows)]
        max_rows: u64,
        /// Stop the query when the process has grown by this many bytes since it began
        /// (exit 3).
        #[arg(long, value_name = "BYTES", default_value_t = 4 << 30, value_parser = flags::max_file_size)]
        max_query_memory: u64,
    },
    /// Evaluate the rules over the KB and print or count the facts of a predicate.
    ///
    /// With --no-kb only the given rule files run, on the facts they state
    /// (`asmkb infer --no-kb --rules chain.dl --count path`).
    Infer {
        #[command(flatten)]
        kb: KbArgs,
        #[command(flatten)]
        rules: RuleArgs,
        /// A mission to load with the KB.
        #[arg(long, value_name = "FILE")]
        mission: Option<PathBuf>,
        /// Count the facts of this predicate (`path`, `asm:mustPrecede`).
        #[arg(long, value_name = "PRED", conflicts_with = "print")]
        count: Option<String>,
        /// Print the facts of this predicate.
        #[arg(long, value_name = "PRED")]
        print: Option<String>,
        /// JSON output.
        #[arg(long)]
        json: bool,
    },
    /// List the skills and skill primitives that apply to a part type or to a mission's
    /// attachments, with --explain for the proofs.
    Skills {
        #[command(flatten)]
        kb: KbArgs,
        #[command(flatten)]
        rules: RuleArgs,
        /// A mission file: list the skills of each attachment.
        #[arg(required_unless_present = "part_type", conflicts_with = "part_type")]
        mission: Option<PathBuf>,
        /// A part type (its local name, e.g. `dowel`): the skills it admits.
        #[arg(long, value_name = "T")]
        part_type: Option<String>,
        /// Only this attachment of the mission.
        #[arg(long, value_name = "ID")]
        attachment: Option<String>,
        /// Print the proof of each skill.
        #[arg(long)]
        explain: bool,
        /// JSON output.
        #[arg(long)]
        json: bool,
    },
    /// Explain why a fact holds: a proof of minimal height naming rules and base facts.
    ///
    /// FACT is `pred(arg, ...)` with prefixed names; `m:` is the loaded mission, e.g.
    /// `asmkb explain 'asm:applicableSkill(m:a1, asm:screw)' --mission examples/paper-example.yaml`.
    Explain {
        #[command(flatten)]
        kb: KbArgs,
        #[command(flatten)]
        rules: RuleArgs,
        /// The fact to explain.
        fact: String,
        /// A mission to load with the KB.
        #[arg(long, value_name = "FILE")]
        mission: Option<PathBuf>,
        /// Explain why the fact does NOT hold: for each rule that could derive it, the
        /// first premise that fails, with the bindings (exit 1 if the fact holds).
        #[arg(long)]
        why_not: bool,
        /// With --why-not: how many levels of derived premises to explain.
        #[arg(long, value_name = "N", default_value_t = 4, requires = "why_not")]
        depth: usize,
        /// JSON output.
        #[arg(long)]
        json: bool,
    },
    /// Order the mission's attachments (the paper's mission planner), or replan from a
    /// contingent state with --done.
    ///
    /// Prints the steps as `[0] pC+pD -> [0] +pB -> [0] +pA` (the subassembly each step
    /// makes, named by the step that began it, and what the step adds to it), and the
    /// least-commitment levels.
    Plan {
        #[command(flatten)]
        kb: KbArgs,
        #[command(flatten)]
        rules: RuleArgs,
        #[command(flatten)]
        limits: HtnLimitArgs,
        /// The mission file.
        mission: PathBuf,
        /// Attachments already done, comma-separated, in the order they were done.
        #[arg(long, value_name = "A,B,...")]
        done: Option<String>,
        /// A JSON state {"done": ["a2", ...]} (added to --done).
        #[arg(long, value_name = "FILE")]
        state: Option<PathBuf>,
        /// Print the proof of the contingency's classification.
        #[arg(long)]
        explain: bool,
        /// JSON output.
        #[arg(long)]
        json: bool,
        /// Print the precedence graph in DOT.
        #[arg(long)]
        dot: bool,
        /// Render the precedence graph to an SVG file (no graphviz needed).
        #[arg(long, value_name = "FILE")]
        svg: Option<PathBuf>,
        /// Also plan the tasks (HTN): skills and grounded primitives for each step,
        /// validated by replaying them.
        #[arg(long)]
        tasks: bool,
    },
    /// Synthesize the behavior tree (BehaviorTree.CPP v4 XML) of a mission, with the
    /// KB's precompiled repairs.
    Bt {
        #[command(flatten)]
        kb: KbArgs,
        #[command(flatten)]
        rules: RuleArgs,
        #[command(flatten)]
        limits: PlanLimitArgs,
        /// The mission file.
        mission: PathBuf,
        /// Write the XML to this file (stdout otherwise).
        #[arg(short = 'o', long, value_name = "FILE")]
        output: Option<PathBuf>,
        /// Print the trees in DOT.
        #[arg(long)]
        dot: bool,
        /// Draw every tree to an SVG file: the main tree, then each SubTree once, left to right.
        #[arg(long, value_name = "FILE")]
        svg: Option<PathBuf>,
        /// Print a JSON summary instead of the XML: {"mission", "trees", "nodes",
        /// "models", "file": the -o FILE written or null, "svg": FILE or null}. The XML
        /// goes only to -o FILE (without -o it is not written).
        #[arg(long, conflicts_with = "dot")]
        json: bool,
    },
    /// Synthesize the tree and run it in the simulated world (or run a given tree).
    Run {
        #[command(flatten)]
        kb: KbArgs,
        #[command(flatten)]
        rules: RuleArgs,
        #[command(flatten)]
        limits: PlanLimitArgs,
        /// The mission file (or --mission with --tree).
        #[arg(required_unless_present = "mission_flag")]
        mission: Option<PathBuf>,
        /// The mission, when running a given --tree.
        #[arg(long = "mission", value_name = "FILE", id = "mission_flag")]
        mission_flag: Option<PathBuf>,
        /// Run this BehaviorTree.CPP XML file instead of synthesizing one.
        #[arg(long, value_name = "FILE")]
        tree: Option<PathBuf>,
        /// JSON run report.
        #[arg(long)]
        json: bool,
        /// Inject a fault `NAME[@TARGET][:ARG]` (repeatable), e.g. `not-detected@pC`,
        /// `grasp-failed@pB:3`, `part-substituted:dowel`, `out-of-order@a2`.
        #[arg(long, value_name = "NAME[@TARGET][:ARG]", conflicts_with = "tree")]
        inject: Vec<String>,
        /// Per-action probability of a random first-order or platform fault.
        #[arg(long, value_name = "R", default_value_t = 0.0, conflicts_with = "tree", value_parser = flags::probability)]
        fault_rate: f64,
        /// Seed of the random faults.
        #[arg(long, value_name = "S", default_value_t = 1)]
        seed: u64,
        /// Explain each contingency: symptom, class and repair with their proofs.
        #[arg(long)]
        explain: bool,
        /// Append each finished primitive and attachment to FILE (fsync'd) as it runs.
        #[arg(long, value_name = "FILE", conflicts_with = "tree")]
        journal: Option<PathBuf>,
        /// Continue a crashed run from its journal without repeating finished work.
        #[arg(long, value_name = "FILE", conflicts_with = "tree")]
        resume: Option<PathBuf>,
        /// With --journal: start the journal anew even if FILE holds one (which is
        /// refused otherwise: continue it with --resume FILE).
        #[arg(long, requires = "journal")]
        overwrite: bool,
        /// Stop the run (exit 3) when the tree has been ticked this many times without
        /// finishing.
        #[arg(long, value_name = "N", default_value_t = DEFAULT_MAX_TICKS, value_parser = flags::max_ticks)]
        max_ticks: usize,
        /// Compute the replan from each new set of attachments done ahead of need, on a
        /// worker thread, and speculatively the replans from that set plus one of the
        /// next attachments done early (an out-of-order contingency) and the pipeline
        /// rebuilt with each look-alike type of the step in hand's parts (a part
        /// substitution), so a repair that replans finds its tree ready (as a robot
        /// would run); the report is the same. Costs the worker about 0.1 s per
        /// attachment done, and about 37 ms per look-alike, on the WRS example.
        #[arg(long, conflicts_with = "tree")]
        anticipate: bool,
        /// With --anticipate: whenever the attachments done change (not while --resume
        /// replays), wait until the worker has computed what it was asked, as a robot's
        /// motions would let it (the simulated actions take no time, so without this an
        /// anticipated replan may still be computing when the failure comes); the report
        /// is the same.
        #[arg(long, requires = "anticipate")]
        wait_for_worker: bool,
        /// Print to stderr, for each decision, the wall-clock time from the failure to
        /// the contingency classified and the tree ready to tick, and their p50/p99.
        #[arg(long, conflicts_with = "tree")]
        timing: bool,
        #[command(flatten)]
        episodes: store::EpisodeArgs,
    },
    /// Monte Carlo: run the mission many times with random faults of the KB's mix at a
    /// per-action rate, in three arms on the same trial seeds: `none` (no repairs, the
    /// first fault ends the trial), `retry` (no precompiled repairs, a root failure
    /// re-ticks the root up to --retry-limit times) and `repairs` (precompiled repairs
    /// and the escalation ladder).
    Eval {
        #[command(flatten)]
        kb: KbArgs,
        #[command(flatten)]
        rules: RuleArgs,
        #[command(flatten)]
        limits: PlanLimitArgs,
        /// The mission file.
        mission: PathBuf,
        /// Trials per arm.
        #[arg(long, value_name = "N", default_value_t = 1000, value_parser = flags::trials)]
        trials: usize,
        /// Per-action probability of a random fault.
        #[arg(long, value_name = "R", default_value_t = 0.1, value_parser = flags::probability)]
        fault_rate: f64,
        /// Seed of the trials' random faults (trial i of every arm uses the same derived
        /// seed, so the arms meet the same faults).
        #[arg(long, value_name = "S", default_value_t = 1)]
        seed: u64,
        /// The arms to run, comma-separated (none, retry, repairs).
        #[arg(long, value_name = "ARMS", default_value = "none,retry,repairs")]
        arms: String,
        /// Root re-ticks of the `retry` arm.
        #[arg(long, value_name = "N", default_value_t = 3, value_parser = flags::retry_limit)]
        retry_limit: usize,
        /// Weights of the fault mix overriding the KB's asm:mixWeight, e.g.
        /// `--mix jammed=0,grasp-failed=2`.
        #[arg(long, value_name = "NAME=W,...")]
        mix: Option<String>,
        /// Evaluate at each of these fault rates (comma-separated) instead of one.
        #[arg(long, value_name = "R,R,...")]
        sweep: Option<String>,
        /// Write an SVG chart of success against fault rate for the arms, with their
        /// 95% intervals (at the --sweep rates, by default 0.01,0.05,0.1,0.2,0.3).
        #[arg(long, value_name = "FILE")]
        svg: Option<PathBuf>,
        /// JSON report (one object, or an array of them with --sweep).
        #[arg(long)]
        json: bool,
        /// No progress bar (it is drawn only when stderr is a terminal anyway).
        #[arg(long, short = 'q')]
        quiet: bool,
        /// Ticks of the tree per trial; a trial that has not finished by then fails.
        #[arg(long, value_name = "N", default_value_t = DEFAULT_MAX_TICKS, value_parser = flags::max_ticks)]
        max_ticks: usize,
        /// Worker threads (default: one per core); the report is the same for any number.
        #[arg(long, value_name = "N", value_parser = flags::threads)]
        threads: Option<usize>,
        #[command(flatten)]
        episodes: store::EpisodeArgs,
    },
    /// Write a synthetic mission of a controlled size and structure (deterministic per
    /// seed), for benchmarks and scaling curves.
    Generate {
        /// Number of parts (tiles and screws): the largest count a stack of tiles with
        /// `--fasteners` screws on each tile but the base can have without going over N
        /// (N = 1000 with one screw a tile gives 500 tiles and 499 screws; `--json` says
        /// what was written).
        #[arg(long, value_name = "N", value_parser = flags::parts)]
        parts: usize,
        /// The seed of the random choices (the same seed gives the same mission).
        #[arg(long, value_name = "S", default_value_t = 1)]
        seed: u64,
        /// How the tiles stack.
        #[arg(long, value_enum, default_value_t = flags::ShapeArg::Chain)]
        shape: flags::ShapeArg,
        /// Screws per tile, 0 to 2 (a stack-tile has four tapped holes: its own
        /// screws' and those of the tiles on it).
        #[arg(long, value_name = "F", default_value_t = 1, value_parser = flags::fasteners)]
        fasteners: usize,
        /// The file to write (stdout otherwise).
        #[arg(short = 'o', long, value_name = "FILE")]
        output: Option<PathBuf>,
        /// Print a JSON summary of what was written: {"file", "name", "parts", "tiles",
        /// "screws", "attachments", "shape", "seed", "fasteners"}. Needs -o FILE (the
        /// YAML goes there, the summary to stdout: stdout cannot hold both).
        #[arg(long, requires = "output")]
        json: bool,
        /// No progress bar (drawn on stderr only when it is a terminal, once generating
        /// has taken about a second: large --parts).
        #[arg(long, short = 'q')]
        quiet: bool,
    },
    /// Time every pipeline stage on generated missions of growing size, and fit the
    /// growth exponents (figures for BENCHMARKS.md).
    Bench {
        #[command(flatten)]
        kb: KbArgs,
        #[command(flatten)]
        rules: RuleArgs,
        #[command(flatten)]
        limits: PlanLimitArgs,
        /// Mission sizes in parts, comma-separated; the growth exponents are fitted from
        /// the sizes of at least 1,000 parts, so give two or more of those.
        #[arg(
            long,
            value_name = "N,...",
            default_value = "1000,3000,10000",
            value_delimiter = ',',
            value_parser = flags::parts
        )]
        sizes: Vec<usize>,
        /// Repetitions per size (the median is reported), taken in rounds that measure
        /// every size once, so that a slow minute of a loaded machine falls on every
        /// size alike rather than on all the repetitions of one.
        #[arg(long, value_name = "N", default_value_t = 3, value_parser = flags::reps)]
        reps: usize,
        /// Seed of the generated missions (`asmkb generate --seed`).
        #[arg(long, value_name = "S", default_value_t = 1)]
        seed: u64,
        /// JSON output.
        #[arg(long)]
        json: bool,
        /// No progress bar (drawn on stderr only when it is a terminal, after about a
        /// second) and no "measuring" lines.
        #[arg(long, short = 'q')]
        quiet: bool,
    },
    /// Turn criterion's results of `cargo bench --bench scale` into a table of time
    /// against size per stage, the fitted growth exponents, and one log-log SVG chart per
    /// stage (and one of peak heap where the bench measured it).
    BenchReport {
        /// criterion's result folder (TARGET_DIR/criterion).
        #[arg(long, value_name = "DIR", default_value = "target/criterion")]
        criterion: PathBuf,
        /// Write one SVG chart per stage (STAGE.svg, and STAGE.memory.svg of its peak heap
        /// where the bench wrote memory.json) into this folder (created if needed).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Which of criterion's point estimates to report.
        #[arg(long, value_enum, default_value_t = bench_report::Statistic::Median)]
        statistic: bench_report::Statistic,
        /// Fit the growth exponent over the sizes from this many parts up.
        #[arg(long, value_name = "N", default_value_t = 1000, value_parser = flags::fit_from)]
        fit_from: usize,
        /// Only the benchmark groups whose id starts with this; the stage is the rest.
        #[arg(long, value_name = "PREFIX", default_value = "scale/")]
        group_prefix: String,
        /// JSON output: {"statistic", "fit_from", "stages": [{"stage", "points":
        /// [{"parts", "seconds"}], "exponent"}]}.
        #[arg(long)]
        json: bool,
    },
    /// List the mates of a mission's attachments: which feature of the moving part joins
    /// which feature of each passive part, of what kind and fit, and why it was chosen;
    /// exits 1 with the reasons when an attachment cannot be joined.
    Mates {
        #[command(flatten)]
        kb: KbArgs,
        #[command(flatten)]
        rules: RuleArgs,
        /// The mission file.
        mission: PathBuf,
        /// JSON output: {"mission", "ok", "attachments": [{"id", "type", "mates":
        /// [{"moving", "passive", "kind", "fit", "why"}]}], "diagnostics"}.
        #[arg(long)]
        json: bool,
    },
    /// Serve the knowledge base over HTTP/JSON: post missions, get plans and trees,
    /// report a tree's failures and get the repair (docs/SERVICE.md). Stops cleanly on
    /// SIGINT or SIGTERM.
    Serve {
        #[command(flatten)]
        kb: KbArgs,
        #[command(flatten)]
        rules: RuleArgs,
        #[command(flatten)]
        limits: PlanLimitArgs,
        /// The address to listen on (port 0 picks a free one; the address bound is
        /// printed on the first line of standard output).
        #[arg(long, value_name = "HOST:PORT", default_value = "127.0.0.1:7700")]
        bind: std::net::SocketAddr,
        /// Refuse request bodies larger than this many bytes (413).
        #[arg(long, value_name = "BYTES", default_value_t = 4 << 20, value_parser = flags::max_body)]
        max_body: usize,
        /// Missions held at once; one more is refused (503) until one is deleted.
        #[arg(long, value_name = "N", default_value_t = 64, value_parser = flags::max_missions)]
        max_missions: usize,
        /// Decisions for one contingency before the server stops it safely.
        #[arg(long, value_name = "N", default_value_t = 16, value_parser = flags::max_decisions)]
        max_decisions: usize,
        #[command(flatten)]
        episodes: store::EpisodeArgs,
    },
    /// Work with a SPARQL store holding the KB (docs/STORE.md).
    Kb {
        #[command(subcommand)]
        action: KbCommand,
    },
    /// Print the statistics of recorded episodes the KB's query computes (per repair,
    /// contingency kind, part type and cell: trials, recoveries, mean actions), from the
    /// `--kb-endpoint` store or an `--episodes` file.
    Stats {
        #[command(flatten)]
        kb: KbArgs,
        #[command(flatten)]
        rules: RuleArgs,
        /// Read the episodes from this file (`--record-to FILE.ttl` wrote it) or query
        /// URL instead of the `--kb-endpoint` store.
        #[arg(long, value_name = "FILE.ttl|URL")]
        episodes: Option<String>,
        /// JSON output: {"source", "min_trials", "rows": [{"repair", "kind",
        /// "part_type", "cell", "trials", "successes", "mean_actions", "mean_seconds"}]}.
        #[arg(long)]
        json: bool,
    },
    /// List the facts derived from geometry: features from shapes, fit classes, casts
    /// along each approach and the blocked-by relations they imply, compared with the
    /// declared ones.
    Geometry {
        #[command(flatten)]
        kb: KbArgs,
        #[command(flatten)]
        rules: RuleArgs,
        /// The mission file.
        mission: PathBuf,
        /// JSON output.
        #[arg(long)]
        json: bool,
    },
    /// Print a shell completion script for asmkb, generated from these definitions
    /// (bash: `asmkb completions bash > ~/.local/share/bash-completion/completions/asmkb`).
    Completions {
        /// The shell to complete in.
        #[arg(value_enum)]
        shell: flags::ShellArg,
    },
    /// Write the manual pages (roff), generated from these definitions: asmkb.1 on
    /// standard output, or with -o DIR asmkb.1 and one asmkb-COMMAND.1 per subcommand.
    Man {
        /// Write the pages into this folder (created if needed) instead of printing
        /// asmkb.1 (`man -l DIR/asmkb.1` shows one).
        #[arg(short = 'o', long = "out", value_name = "DIR")]
        out: Option<PathBuf>,
    },
    /// Run the main job on the bundled examples: load, check, summarize and query them.
    Demo {
        #[command(flatten)]
        kb: KbArgs,
        #[command(flatten)]
        rules: RuleArgs,
        #[command(flatten)]
        limits: PlanLimitArgs,
        /// JSON output: an array of one object per example, {"file", "summary" (as
        /// `check --json`'s), "query": {"what", "sparql", "results" (SPARQL JSON)},
        /// "skills": `{attachment: [skill]}`, "why_a1_is_screwed": proof text or null,
        /// "mission_order": {"steps", "levels", "order"}, "contingencies": [{"done",
        /// "what", "class", "order"}], "task_plan": {"primitives", "valid"}, "tree":
        /// {"trees", "nodes"}, "nominal_run": {"status", "actions", "attachments_done"},
        /// "faults": [{"inject", "what", "status", "contingencies": [{"name", "symptom",
        /// "level", "order", "axis", "repair", "outcome"}]}]}.
        #[arg(long)]
        json: bool,
    },
}

/// Ticks of a run's tree before it is stopped (`run`, `eval`): a tick runs the tree
/// until an action reports RUNNING, so a run of the bundled examples takes a handful.
pub const DEFAULT_MAX_TICKS: usize = 100_000;

/// Parses the command line and runs it; the binary's `main` is just this.
pub fn run() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    match execute(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(f @ Failure::Invalid(_)) => {
            let code = f.exit_code();
            let Failure::Invalid(mut diags) = f else {
                unreachable!("matched as Invalid")
            };
            diag::sort(&mut diags);
            report(&diags);
            ExitCode::from(code)
        }
        Err(Failure::Reported(code)) => ExitCode::from(code),
        Err(Failure::Limit(d)) => {
            report(std::slice::from_ref(&d));
            ExitCode::from(3)
        }
        Err(Failure::Internal(msg)) => {
            eprintln!("error: {}", diag::escape_lines(&msg));
            ExitCode::from(4)
        }
    }
}

pub(crate) fn report(diags: &[Diagnostic]) {
    let mut err = std::io::stderr().lock();
    let errors = diags.iter().filter(|d| d.is_error()).count();
    for d in diags {
        let _ = writeln!(err, "{d}");
    }
    if errors > 0 {
        let _ = writeln!(
            err,
            "{errors} error{} found",
            if errors == 1 { "" } else { "s" }
        );
    }
}

impl KbArgs {
    /// The shipped ontology and KB under `home`, no extra files, the default size limit.
    pub fn shipped(home: impl Into<PathBuf>) -> KbArgs {
        KbArgs {
            home: Some(home.into()),
            kb: Vec::new(),
            no_kb: false,
            max_file_size: crate::kb::DEFAULT_MAX_FILE_SIZE,
            max_yaml_nodes: None,
            kb_endpoint: Vec::new(),
            kb_graph: Vec::new(),
            update_endpoint: None,
        }
    }

    /// The flags as the workspace's settings.
    pub fn settings(&self) -> KbSettings {
        KbSettings {
            home: self.home.clone(),
            kb: self.kb.clone(),
            no_kb: self.no_kb,
            max_file_size: self.max_file_size,
            max_yaml_nodes: self.max_yaml_nodes,
            remote: crate::store::kb::RemoteKb::new(
                self.kb_endpoint.clone(),
                self.kb_graph.clone(),
            ),
        }
    }
}

/// The workspace the flags describe; a limit that is not a positive number of seconds
/// is a usage error.
pub fn workspace(kb: &KbArgs, rules: &RuleArgs) -> Result<Workspace, Failure> {
    Ok(Workspace::new(kb.settings(), rules.settings()?))
}

/// Reads a mission file (bounded, UTF-8 checked) and parses it.
pub fn read_mission(path: &Path, max_bytes: u64) -> Result<mission::Mission, Vec<Diagnostic>> {
    crate::workspace::read_mission(MissionSource::File(path), max_bytes)
}

/// Loads the KB and, if given, a mission; prints the KB's warnings.
pub fn load_all(kb: &KbArgs, mission: Option<&Path>) -> Result<KnowledgeBase, Failure> {
    let ws = Workspace::new(kb.settings(), Default::default());
    let (kbase, warnings) = ws.load(mission.map(MissionSource::File))?;
    report(&warnings);
    Ok(kbase)
}

/// The workspace's pipeline for a mission file, its warnings printed.
pub fn pipeline(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: &Path,
    done: &[String],
) -> Result<Pipeline, Failure> {
    let p = workspace(kb, rules)?.pipeline(MissionSource::File(mission), done)?;
    report(&p.reasoned.warnings);
    Ok(p)
}

fn execute(cmd: Command) -> Result<(), Failure> {
    match cmd {
        Command::Check {
            kb,
            rules,
            mission,
            json,
        } => cmd_check(&kb, &rules, mission.as_deref(), json),
        Command::Query {
            kb,
            rules,
            mission,
            query,
            query_text,
            file,
            format,
            json,
            reason,
            no_reason,
            query_timeout,
            max_rows,
            max_query_memory,
        } => cmd_query(
            &kb,
            &rules,
            mission.as_deref(),
            QuerySettings {
                text: query.or(query_text),
                file,
                format: if json {
                    crate::kb::QueryFormat::Json
                } else {
                    format
                },
                reason: match (reason, no_reason) {
                    (true, _) => Some(true),
                    (_, true) => Some(false),
                    _ => None,
                },
                limits: crate::kb::QueryLimits {
                    timeout: std::time::Duration::from_secs_f64(query_timeout),
                    max_rows,
                    max_memory: max_query_memory,
                    exit_when_stuck: Some(std::time::Duration::from_secs(2)),
                },
            },
        ),
        Command::Infer {
            kb,
            rules,
            mission,
            count,
            print,
            json,
        } => reason::cmd_infer(&kb, &rules, mission.as_deref(), count, print, json),
        Command::Skills {
            kb,
            rules,
            mission,
            part_type,
            attachment,
            explain,
            json,
        } => reason::cmd_skills(
            &kb,
            &rules,
            mission.as_deref(),
            part_type.as_deref(),
            attachment.as_deref(),
            explain,
            json,
        ),
        Command::Explain {
            kb,
            rules,
            fact,
            mission,
            why_not,
            depth,
            json,
        } => match why_not {
            true => reason::cmd_why_not(&kb, &rules, &fact, mission.as_deref(), depth, json),
            false => reason::cmd_explain(&kb, &rules, &fact, mission.as_deref(), json),
        },
        Command::Plan {
            kb,
            rules,
            limits,
            mission,
            done,
            state,
            explain,
            json,
            dot,
            svg,
            tasks,
        } => {
            let rules = rules.with_htn_limits(limits);
            let done = plan::done_list(done.as_deref(), state.as_deref())?;
            if tasks {
                let p = pipeline(&kb, &rules, &mission, &done)?;
                return execute::print_tasks(&p, json);
            }
            plan::cmd_plan(
                &kb,
                &rules,
                &plan::PlanSettings {
                    mission: &mission,
                    done,
                    json,
                    explain,
                    dot,
                    svg,
                },
            )
        }
        Command::Bt {
            kb,
            rules,
            limits,
            mission,
            output,
            dot,
            svg,
            json,
        } => execute::cmd_bt(
            &kb,
            &rules.with_limits(limits),
            &mission,
            &execute::BtOutputs {
                xml: output.as_deref(),
                dot,
                svg: svg.as_deref(),
                json,
            },
        ),
        Command::Run {
            kb,
            rules,
            limits,
            mission,
            mission_flag,
            tree,
            json,
            inject,
            fault_rate,
            seed,
            explain,
            journal,
            resume,
            overwrite,
            max_ticks,
            anticipate,
            wait_for_worker,
            timing,
            episodes,
        } => {
            let rules = rules.with_limits(limits);
            let m = mission.or(mission_flag).ok_or_else(|| {
                Failure::Invalid(vec![
                    Diagnostic::error("usage", "no mission given").hint("asmkb run MISSION"),
                ])
            })?;
            if tree.is_some() && (episodes.record_to.is_some() || episodes.episodes.is_some()) {
                return Err(Diagnostic::error(
                    "usage",
                    "--record-to and --episodes apply to a run of the synthesized tree, not --tree",
                )
                .hint("drop --tree, or drop --record-to / --episodes")
                .into());
            }
            if !inject.is_empty()
                || fault_rate != 0.0
                || explain
                || journal.is_some()
                || resume.is_some()
                || anticipate
                || timing
                || episodes.record_to.is_some()
                || episodes.episodes.is_some()
            {
                return contingency::cmd_run_faults(
                    &kb,
                    &rules,
                    &m,
                    &inject,
                    fault_rate,
                    seed,
                    explain,
                    json,
                    journal.as_deref(),
                    resume.as_deref(),
                    max_ticks,
                    contingency::Anticipation {
                        on: anticipate,
                        wait_for_worker,
                        timing,
                        overwrite,
                    },
                    &episodes,
                );
            }
            execute::cmd_run(&kb, &rules, &m, tree.as_ref(), json, max_ticks)
        }
        Command::Eval {
            kb,
            rules,
            limits,
            mission,
            trials,
            fault_rate,
            seed,
            arms,
            retry_limit,
            mix,
            sweep,
            svg,
            json,
            quiet,
            max_ticks,
            threads,
            episodes,
        } => contingency::cmd_eval(
            &kb,
            &rules.with_limits(limits),
            &mission,
            &contingency::EvalArgs {
                trials,
                fault_rate,
                seed,
                arms,
                retry_limit,
                mix,
                sweep,
                svg,
                json,
                quiet,
                max_ticks,
                threads,
                episodes,
            },
        ),
        Command::Generate {
            parts,
            seed,
            shape,
            fasteners,
            output,
            json,
            quiet,
        } => {
            if parts < 2 {
                return Err(
                    Diagnostic::error("usage", format!("--parts {parts} is too small"))
                        .hint("a mission needs at least two parts")
                        .into(),
                );
            }
            let spec = crate::generate::GenSpec {
                parts,
                seed,
                shape: shape.into(),
                fasteners,
            };
            let bar = crate::progress::Progress::new("generate", 1, !quiet);
            let text = crate::generate::generate_with_progress(&spec, &mut |done, total| {
                bar.set_total(total);
                bar.set(done);
            });
            let Some(path) = output else {
                bar.finish();
                return to_stdout(|w| w.write_all(text.as_bytes()));
            };
            bar.label(&format!("generate: writing {}", path.display()));
            write_atomically(&path, text.as_bytes())?;
            bar.finish();
            if json {
                let c = spec.counts();
                json_to_stdout(&serde_json::json!({
                    "file": path.display().to_string(),
                    "name": spec.name(),
                    "parts": c.parts,
                    "tiles": c.tiles,
                    "screws": c.screws,
                    "attachments": c.attachments,
                    "shape": format!("{:?}", spec.shape).to_lowercase(),
                    "seed": seed,
                    "fasteners": fasteners,
                }))?;
            }
            Ok(())
        }
        Command::Bench {
            kb,
            rules,
            limits,
            sizes,
            reps,
            seed,
            json,
            quiet,
        } => bench::cmd_bench(
            &kb,
            &rules.with_limits(limits),
            &bench::Settings {
                sizes: &sizes,
                reps,
                seed,
                json,
                quiet,
            },
        ),
        Command::BenchReport {
            criterion,
            out,
            statistic,
            fit_from,
            group_prefix,
            json,
        } => bench_report::cmd_bench_report(&bench_report::Settings {
            criterion: &criterion,
            group_prefix: &group_prefix,
            statistic,
            fit_from,
            out: out.as_deref(),
            json,
        }),
        Command::Geometry {
            kb,
            rules,
            mission,
            json,
        } => geometry::cmd_geometry(&kb, &rules, &mission, json),
        Command::Serve {
            kb,
            rules,
            limits,
            bind,
            max_body,
            max_missions,
            max_decisions,
            episodes,
        } => {
            let ws = workspace(&kb, &rules.with_limits(limits))?;
            let (learning, on_decision) = store::serve_hooks(&kb, &episodes, &ws)?;
            let settings = crate::serve::Settings {
                bind,
                max_body,
                max_missions,
                max_decisions,
                learning,
                on_decision,
                ..Default::default()
            };
            crate::serve::serve(ws, settings, |addr| {
                println!("asmkb serve: listening on http://{addr}");
                let _ = std::io::stdout().flush();
            })
        }
        Command::Mates {
            kb,
            rules,
            mission,
            json,
        } => mates::cmd_mates(&kb, &rules, &mission, json),
        Command::Kb {
            action: KbCommand::Push(a),
        } => store::cmd_push(&a),
        Command::Stats {
            kb,
            rules,
            episodes,
            json,
        } => store::cmd_stats(&kb, &rules, episodes.as_deref(), json),
        Command::Completions { shell } => to_stdout(|w| {
            clap_complete::generate(
                clap_complete::Shell::from(shell),
                &mut <Cli as clap::CommandFactory>::command(),
                "asmkb",
                w,
            );
            Ok(())
        }),
        Command::Man { out } => man::cmd_man(out.as_deref()),
        Command::Demo {
            kb,
            rules,
            limits,
            json,
        } => demo::run(&kb, &rules.with_limits(limits), json),
    }
}

/// What `asmkb query` was asked.
struct QuerySettings {
    text: Option<String>,
    file: Option<PathBuf>,
    format: crate::kb::QueryFormat,
    /// `Some(true)`: --reason, `Some(false)`: --no-reason, `None`: when the query can
    /// see what the rules derive.
    reason: Option<bool>,
    limits: crate::kb::QueryLimits,
}

fn cmd_query(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: Option<&Path>,
    q: QuerySettings,
) -> Result<(), Failure> {
    use crate::kb::KbError;
    let query_failure = |e: KbError| match e {
        KbError::Output(m) => Failure::Internal(format!("cannot write to standard output: {m}")),
        e => Failure::Invalid(vec![Diagnostic::from(&e)]),
    };
    let text = match (q.text, q.file) {
        (Some(q), _) => q,
        (None, Some(f)) => {
            let shown = f.display().to_string();
            let bytes =
                crate::kb::load::read_bounded(&f, &shown, kb.max_file_size).map_err(|d| {
                    if d.code == "io" {
                        d.hint("pass the query text directly or a readable file with --file")
                    } else {
                        d
                    }
                })?;
            String::from_utf8(bytes).map_err(|_| {
                Diagnostic::error("invalid-utf8", format!("{shown} is not valid UTF-8"))
                    .hint("save the query as UTF-8")
            })?
        }
        (None, None) => unreachable_usage()?,
    };
    // the query's shape is checked before the KB is loaded
    crate::kb::query_stream::check_shape(&text).map_err(query_failure)?;
    let ws = workspace(kb, rules)?;
    let (kbase, warnings, program) = ws.load_with_program(mission.map(MissionSource::File))?;
    // parsed with the loaded files' prefixes: its form decides the formats, what it
    // names whether the rules must run
    let scope = kbase.query_scope(&text, &program).map_err(query_failure)?;
    q.format.check(scope.form).map_err(query_failure)?;
    let kbase = if q.reason.unwrap_or(scope.sees_derived) {
        let (mut r, geometry) = ws.reason_loaded(kbase, warnings, program, true)?;
        r.warnings.extend(geometry.warnings);
        report(&r.warnings);
        r.kb
    } else {
        let mut warnings = warnings;
        let shapes = crate::kb::geometry::check_shapes(&kbase);
        if shapes.iter().any(Diagnostic::is_error) {
            warnings.extend(shapes);
            return Err(Failure::Invalid(warnings));
        }
        report(&warnings);
        kbase
    };
    let limits = q.limits;
    // the query thread writes standard output (through a buffer) as results come
    let mut w = std::io::BufWriter::with_capacity(1 << 16, std::io::stdout());
    let end = kbase.query_streamed(&text, q.format, &limits, &mut w);
    let _ = w.flush();
    match end {
        Ok(crate::kb::QueryEnd::Complete) => Ok(()),
        Ok(crate::kb::QueryEnd::Limit(l)) => Err(Failure::Limit(
            Diagnostic::error("query-limit", l.describe(&limits))
                .hint(format!("raise the limit with {}", l.flag())),
        )),
        Err(KbError::Output(m)) if m.contains("roken pipe") => Ok(()),
        Err(e) => Err(query_failure(e)),
    }
}

fn unreachable_usage() -> Result<String, Failure> {
    Err(Failure::Invalid(vec![
        Diagnostic::error("usage", "no query given").hint("pass QUERY or --file FILE"),
    ]))
}

fn cmd_check(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: Option<&Path>,
    json: bool,
) -> Result<(), Failure> {
    let result = reason(kb, rules, mission).and_then(|r| {
        r.require_mates()?;
        let mut s =
            r.kb.summary()
                .map_err(|e| Failure::Internal(e.to_string()))?;
        let stats = r.model.stats();
        s.rules = r.program.rule_count();
        s.derived = stats.derived_facts;
        Ok((r.kb, s))
    });
    if json {
        let (ok, summary, diags) = match &result {
            Ok((_, s)) => (true, Some(summary_json(s)), Vec::new()),
            Err(Failure::Invalid(d)) => {
                let mut d = d.clone();
                diag::sort(&mut d);
                (false, None, d)
            }
            Err(Failure::Internal(m)) => {
                (false, None, vec![Diagnostic::error("internal", m.clone())])
            }
            Err(Failure::Limit(d)) => (false, None, vec![d.clone()]),
            Err(Failure::Reported(_)) => (false, None, Vec::new()),
        };
        let v = serde_json::json!({
            "ok": ok,
            "summary": summary,
            "diagnostics": diags.iter().map(diag_json).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
        return match result {
            Ok(_) => Ok(()),
            Err(f) => Err(Failure::Reported(f.exit_code())),
        };
    }
    let (_, s) = result?;
    print!("{}", summary_text(&s));
    Ok(())
}

/// Writes to standard output through one buffer, as the output is formatted (a large
/// plan is never built as one string); a closed pipe (`| head`) ends the output quietly.
pub(crate) fn to_stdout(
    f: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), Failure> {
    let mut w = std::io::BufWriter::with_capacity(1 << 16, std::io::stdout().lock());
    match f(&mut w).and_then(|()| w.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(Failure::Internal(format!(
            "cannot write to standard output: {e}"
        ))),
        _ => Ok(()),
    }
}

/// `value` as pretty-printed JSON and a newline on standard output, written as it is
/// serialized (see [`to_stdout`]).
pub(crate) fn json_to_stdout(value: &impl serde::Serialize) -> Result<(), Failure> {
    to_stdout(|w| {
        serde_json::to_writer_pretty(&mut *w, value)?;
        writeln!(w)
    })
}

/// Writes a file through a temporary file in the same folder and a rename, so a crash
/// never leaves a half-written file: `path` is the old file or the whole new one. Every
/// file asmkb writes goes through here (the journal, append-only and synced per line,
/// is the exception).
///
/// The temporary file `.NAME.tmp-PID` is created anew (a stale one is removed first,
/// and a symbolic link planted in its place is never followed), synced, renamed over
/// `path`, and the folder is synced so that the rename survives a power loss too. On
/// failure the temporary file is removed and `path` is untouched. A path that is not a
/// regular file is never renamed over: a character device or a FIFO (`-o /dev/stdout`,
/// a pipe) is written through, a symbolic link's target is replaced through the link
/// (the link stays), anything else is refused ([`crate::fsio::write_file`]).
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), Failure> {
    crate::fsio::write_file(path, bytes).map_err(|e| {
        let hint = if e.kind() == std::io::ErrorKind::InvalidInput {
            "give the path of a regular file (or a character device or FIFO to write through)"
        } else {
            "check that the folder exists and is writable"
        };
        Failure::Invalid(vec![
            Diagnostic::error("io", format!("cannot write {}: {e}", path.display())).hint(hint),
        ])
    })
}

pub fn summary_text(s: &Summary) -> String {
    use crate::diag::{count, count_as};
    let mut out = format!(
        "ok: {} from {}; {}, {}, {}, {}; {} derived {}\n",
        count(s.triples, "triple"),
        count(s.files, "file"),
        count(s.part_types, "part type"),
        count(s.features, "feature"),
        count_as(s.skills, "skill or primitive", "skills and primitives"),
        count(s.repairs, "repair"),
        count(s.rules, "rule"),
        count(s.derived, "fact")
    );
    if let Some(m) = &s.mission {
        out.push_str(&format!(
            "mission {}: {}, {}, {}, {}\n",
            m.name,
            count(m.parts, "part"),
            count(m.attachments, "attachment"),
            count(m.blocked_by, "blocked-by relation"),
            count(m.stability_groups, "stability group")
        ));
    }
    out
}

pub(crate) fn summary_json(s: &Summary) -> serde_json::Value {
    serde_json::json!({
        "files": s.files,
        "triples": s.triples,
        "part_types": s.part_types,
        "features": s.features,
        "skills": s.skills,
        "repairs": s.repairs,
        "rules": s.rules,
        "derived_facts": s.derived,
        "mission": s.mission.as_ref().map(|m| serde_json::json!({
            "name": m.name,
            "parts": m.parts,
            "attachments": m.attachments,
            "blocked_by": m.blocked_by,
            "stability_groups": m.stability_groups,
        })),
    })
}

pub fn diag_json(d: &Diagnostic) -> serde_json::Value {
    d.to_json()
}
