//! `asmkb query`: a user's SPARQL query run within limits, its results written as they
//! come.
//!
//! - Shape: before oxigraph parses it, a pre-scan (which skips strings, IRIs and
//!   comments) refuses a query nested deeper than [`MAX_QUERY_NESTING`] brackets or
//!   longer than [`MAX_QUERY_TOKENS`] tokens; the parser, the optimizer and the
//!   evaluator recurse over the query, and the query runs on a thread with a stack of
//!   [`QUERY_STACK`] bytes, which the largest query the pre-scan lets through fits in
//!   (a chain of 16,000 `UNION`s is tested).
//! - Work: a watchdog thread cancels the evaluation (oxigraph's cancellation token)
//!   when the time limit passes, or when the process has grown by more than the memory
//!   limit since the query began (Linux: `/proc/self/statm`); a row limit stops the
//!   output. A limit reached in the middle of the results ends the document properly
//!   (results as JSON, XML, CSV or TSV; a graph as Turtle, N-Triples, JSON-LD or
//!   RDF/XML) and is reported after it; the table, which is aligned over all its rows,
//!   prints nothing then.

use std::io::Write;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use oxigraph::sparql::results::QueryResultsSerializer;
use oxigraph::sparql::{
    CancellationToken, QueryEvaluationError, QueryResults, SparqlEvaluator, Variable,
};
use oxigraph::store::Store;

use super::KbError;
use super::query::{QueryForm, QueryFormat};
use crate::diag::Location;

/// The deepest bracket nesting (`{`, `(`, `[`) of a query.
pub const MAX_QUERY_NESTING: usize = 128;
/// The most tokens in a query (words, names, literals, punctuation).
pub const MAX_QUERY_TOKENS: usize = 100_000;
/// The stack of the thread that parses, evaluates and writes a query (reserved, not
/// committed: only what the recursion touches is used).
pub const QUERY_STACK: usize = 1 << 30;

/// The work limits of one query.
#[derive(Debug, Clone, Copy)]
pub struct QueryLimits {
    pub timeout: Duration,
    pub max_rows: u64,
    /// Growth of the process's resident memory, in bytes, while the query runs.
    pub max_memory: u64,
    /// When a limit passed and the evaluation has not stopped this long after its
    /// cancellation (oxigraph checks its token only when it reads the store: a sort or
    /// a join over what it already holds goes on), print the limit's diagnostic and
    /// exit the process with code 3 (the command line sets it; `None` waits).
    pub exit_when_stuck: Option<Duration>,
}

impl Default for QueryLimits {
    fn default() -> Self {
        QueryLimits {
            timeout: Duration::from_secs(60),
            max_rows: 1_000_000,
            max_memory: 4 << 30,
            exit_when_stuck: None,
        }
    }
}

/// Which limit stopped a query.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QueryLimit {
    Time,
    Rows,
    Memory,
}

impl QueryLimit {
    /// The flag that raises it.
    pub fn flag(self) -> &'static str {
        match self {
            QueryLimit::Time => "--query-timeout SECONDS",
            QueryLimit::Rows => "--max-rows N",
            QueryLimit::Memory => "--max-query-memory BYTES",
        }
    }

    /// What was reached, for the message.
    pub fn describe(self, l: &QueryLimits) -> String {
        match self {
            QueryLimit::Time => format!(
                "the query reached its time limit ({:.3} s)",
                l.timeout.as_secs_f64()
            ),
            QueryLimit::Rows => format!("the query has more than {} results", l.max_rows),
            QueryLimit::Memory => format!(
                "the query grew the process by more than {} bytes",
                l.max_memory
            ),
        }
    }
}

/// How a streamed query ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QueryEnd {
    /// Every result written.
    Complete,
    /// A limit stopped it; what was written is a complete document (or nothing).
    Limit(QueryLimit),
}

/// Refuses a query nested deeper than [`MAX_QUERY_NESTING`] or longer than
/// [`MAX_QUERY_TOKENS`] tokens, located at the bracket or token that passes the limit.
/// Strings (all four quotings), IRIs and `#` comments are skipped, so a bracket inside
/// them does not count; `<` that does not open an IRI is the operator.
pub fn check_shape(q: &str) -> Result<(), KbError> {
    let b = q.as_bytes();
    let (mut i, mut line, mut line_start) = (0usize, 1usize, 0usize);
    let mut depth = 0usize;
    let mut tokens = 0usize;
    let at = |i: usize, line: usize, line_start: usize| {
        let col = String::from_utf8_lossy(&b[line_start..i]).chars().count() + 1;
        Location::new("<query>", line, col)
    };
    while i < b.len() {
        let c = b[i];
        match c {
            b'\n' => {
                i += 1;
                line += 1;
                line_start = i;
                continue;
            }
            c if c.is_ascii_whitespace() => {
                i += 1;
                continue;
            }
            b'#' => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
                continue;
            }
            _ => {}
        }
        tokens += 1;
        if tokens > MAX_QUERY_TOKENS {
            return Err(KbError::QueryShape {
                loc: at(i, line, line_start),
                message: format!("the query has more than {MAX_QUERY_TOKENS} tokens"),
            });
        }
        match c {
            b'"' | b'\'' => {
                let long = b.get(i + 1) == Some(&c) && b.get(i + 2) == Some(&c);
                i += if long { 3 } else { 1 };
                while i < b.len() {
                    match b[i] {
                        b'\\' => i += 2,
                        x if x == c && !long => {
                            i += 1;
                            break;
                        }
                        x if x == c && b.get(i + 1) == Some(&c) && b.get(i + 2) == Some(&c) => {
                            i += 3;
                            break;
                        }
                        b'\n' => {
                            i += 1;
                            line += 1;
                            line_start = i;
                        }
                        _ => i += 1,
                    }
                }
            }
            b'<' => {
                let mut j = i + 1;
                while j < b.len() && !b"<>\"{}|^`\\ \t\r\n".contains(&b[j]) {
                    j += 1;
                }
                i = if b.get(j) == Some(&b'>') {
                    j + 1
                } else {
                    i + 1
                };
            }
            b'{' | b'(' | b'[' => {
                depth += 1;
                if depth > MAX_QUERY_NESTING {
                    return Err(KbError::QueryShape {
                        loc: at(i, line, line_start),
                        message: format!(
                            "the query nests brackets more than {MAX_QUERY_NESTING} deep"
                        ),
                    });
                }
                i += 1;
            }
            b'}' | b')' | b']' => {
                depth = depth.saturating_sub(1);
                i += 1;
            }
            c if c.is_ascii_alphanumeric() || c >= 0x80 || b"_:?$@-.".contains(&c) => {
                i += 1;
                while i < b.len()
                    && (b[i].is_ascii_alphanumeric() || b[i] >= 0x80 || b"_:-%".contains(&b[i]))
                {
                    i += 1;
                }
            }
            _ => i += 1,
        }
    }
    Ok(())
}

/// The resident memory of the process, in bytes (Linux), read for the memory limit.
fn resident_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = s.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

/// Cancels `token` when the time or memory limit passes; stops when `done` is dropped.
fn watchdog(
    token: CancellationToken,
    limits: QueryLimits,
    why: Arc<AtomicU8>,
    done: mpsc::Receiver<()>,
) {
    let start = Instant::now();
    let base = resident_bytes();
    loop {
        let left = limits.timeout.saturating_sub(start.elapsed());
        if left.is_zero() {
            why.store(1, Ordering::SeqCst);
            token.cancel();
            return stuck(QueryLimit::Time, &limits, &done);
        }
        match done.recv_timeout(left.min(Duration::from_millis(50))) {
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            _ => return,
        }
        if let (Some(b), Some(now)) = (base, resident_bytes())
            && now.saturating_sub(b) > limits.max_memory
        {
            why.store(2, Ordering::SeqCst);
            token.cancel();
            return stuck(QueryLimit::Memory, &limits, &done);
        }
    }
}

/// After a cancellation: waits for the query to stop, or exits the process with code 3
/// when it has not after [`QueryLimits::exit_when_stuck`]. Results are written only
/// once the first one is computed, so a query stuck before it has written nothing.
fn stuck(l: QueryLimit, limits: &QueryLimits, done: &mpsc::Receiver<()>) {
    let Some(grace) = limits.exit_when_stuck else {
        return;
    };
    if let Err(mpsc::RecvTimeoutError::Timeout) = done.recv_timeout(grace) {
        let d = crate::diag::Diagnostic::error("query-limit", l.describe(limits))
            .hint(format!("raise the limit with {}", l.flag()));
        eprintln!("{d}\n1 error found");
        std::process::exit(3);
    }
}

/// Runs `f` on a thread with a [`QUERY_STACK`] stack (the parser recurses over the
/// query).
pub(super) fn on_query_stack<T: Send>(f: impl FnOnce() -> T + Send) -> Result<T, KbError> {
    std::thread::scope(|s| {
        std::thread::Builder::new()
            .name("asmkb-query-parse".into())
            .stack_size(QUERY_STACK)
            .spawn_scoped(s, f)
            .map_err(|e| KbError::QueryEvaluation(format!("cannot start the query thread: {e}")))?
            .join()
            .map_err(|_| KbError::QueryEvaluation("the query parser panicked".into()))
    })
}

/// Parses, evaluates and writes `q` to `out` in `format` within `limits` (see the
/// module documentation), on a thread with a [`QUERY_STACK`] stack.
pub(super) fn run_streamed<W: Write + Send>(
    store: &Store,
    q: &str,
    prefixes: &[(String, String)],
    mission_ns: Option<&str>,
    format: QueryFormat,
    limits: &QueryLimits,
    out: &mut W,
) -> Result<QueryEnd, KbError> {
    check_shape(q)?;
    let token = CancellationToken::new();
    let why = Arc::new(AtomicU8::new(0));
    let (done_tx, done_rx) = mpsc::channel::<()>();
    let limits = *limits;
    std::thread::scope(|s| {
        let dog = {
            let (token, why) = (token.clone(), why.clone());
            s.spawn(move || watchdog(token, limits, why, done_rx))
        };
        let work = std::thread::Builder::new()
            .name("asmkb-query".into())
            .stack_size(QUERY_STACK)
            .spawn_scoped(s, || {
                let r = evaluate_and_write(
                    store, q, prefixes, mission_ns, format, &limits, token, &why, out,
                );
                drop(done_tx);
                r
            });
        let r = match work {
            Ok(h) => h
                .join()
                .unwrap_or_else(|_| Err(KbError::QueryEvaluation("the query panicked".into()))),
            Err(e) => Err(KbError::QueryEvaluation(format!(
                "cannot start the query thread: {e}"
            ))),
        };
        let _ = dog.join();
        match r {
            Err(KbError::QueryEvaluation(m)) if m == CANCELLED => {
                Ok(QueryEnd::Limit(match why.load(Ordering::SeqCst) {
                    2 => QueryLimit::Memory,
                    _ => QueryLimit::Time,
                }))
            }
            Ok(QueryEnd::Limit(QueryLimit::Time)) => {
                Ok(QueryEnd::Limit(match why.load(Ordering::SeqCst) {
                    2 => QueryLimit::Memory,
                    _ => QueryLimit::Time,
                }))
            }
            other => other,
        }
    })
}

const CANCELLED: &str = "\u{0}cancelled";

fn eval_err(e: QueryEvaluationError) -> KbError {
    match e {
        QueryEvaluationError::Cancelled => KbError::QueryEvaluation(CANCELLED.into()),
        e => KbError::QueryEvaluation(e.to_string()),
    }
}

#[allow(clippy::too_many_arguments)]
fn evaluate_and_write<W: Write>(
    store: &Store,
    q: &str,
    prefixes: &[(String, String)],
    mission_ns: Option<&str>,
    format: QueryFormat,
    limits: &QueryLimits,
    token: CancellationToken,
    why: &AtomicU8,
    out: &mut W,
) -> Result<QueryEnd, KbError> {
    // oxigraph checks its token when it reads the store; results computed from what it
    // already holds in memory (a cartesian product's inner side) are not, so each
    // result is checked here too
    let stopped = || why.load(Ordering::Relaxed) != 0;
    let ev = super::query::evaluator(
        SparqlEvaluator::new().with_cancellation_token(token),
        prefixes,
    );
    let mut prepared = ev
        .parse_query(q)
        .map_err(|e| super::query::syntax_error(&e.to_string(), q))?;
    prepared.dataset_mut().set_default_graph_as_union();
    let results = prepared.on_store(store).execute().map_err(eval_err)?;
    format.check(match &results {
        QueryResults::Boolean(_) => QueryForm::Ask,
        QueryResults::Solutions(_) => QueryForm::Select,
        QueryResults::Graph(_) => QueryForm::Construct,
    })?;
    let out_err = |e: std::io::Error| KbError::Output(e.to_string());
    let is_cancel = |e: &QueryEvaluationError| matches!(e, QueryEvaluationError::Cancelled);
    let mut end = QueryEnd::Complete;
    match results {
        QueryResults::Boolean(b) => match format.results() {
            None => writeln!(out, "{b}").map_err(out_err)?,
            Some(f) => {
                QueryResultsSerializer::from_format(f)
                    .serialize_boolean_to_writer(&mut *out, b)
                    .map_err(out_err)?;
                if matches!(format, QueryFormat::Json | QueryFormat::Xml) {
                    writeln!(out).map_err(out_err)?;
                }
            }
        },
        QueryResults::Solutions(sols) => {
            let vars: Vec<Variable> = sols.variables().to_vec();
            if format == QueryFormat::Table {
                let mut rows = Vec::new();
                for s in sols {
                    if stopped() {
                        return Ok(QueryEnd::Limit(QueryLimit::Time));
                    }
                    match s {
                        Ok(s) => {
                            if rows.len() as u64 >= limits.max_rows {
                                return Ok(QueryEnd::Limit(QueryLimit::Rows));
                            }
                            rows.push(s.values().to_vec());
                        }
                        Err(e) if is_cancel(&e) => return Ok(QueryEnd::Limit(QueryLimit::Time)),
                        Err(e) => return Err(eval_err(e)),
                    }
                }
                let names: Vec<String> = vars.iter().map(|v| v.as_str().to_string()).collect();
                out.write_all(super::query::table(&names, &rows, mission_ns).as_bytes())
                    .map_err(out_err)?;
                return Ok(QueryEnd::Complete);
            }
            // the first result before the document's head: a query stopped while it
            // computes its first result has written nothing
            let mut sols = sols.into_iter();
            let first = sols.next();
            let results_format = format
                .results()
                .unwrap_or(oxigraph::sparql::results::QueryResultsFormat::Json);
            let mut ser = QueryResultsSerializer::from_format(results_format)
                .serialize_solutions_to_writer(&mut *out, vars.clone())
                .map_err(out_err)?;
            let mut n = 0u64;
            for s in first.into_iter().chain(sols) {
                if stopped() {
                    end = QueryEnd::Limit(QueryLimit::Time);
                    break;
                }
                match s {
                    Ok(s) => {
                        if n >= limits.max_rows {
                            end = QueryEnd::Limit(QueryLimit::Rows);
                            break;
                        }
                        n += 1;
                        ser.serialize(
                            vars.iter()
                                .zip(s.values())
                                .filter_map(|(v, t)| t.as_ref().map(|t| (v.as_ref(), t.as_ref()))),
                        )
                        .map_err(out_err)?;
                    }
                    Err(e) if is_cancel(&e) => {
                        end = QueryEnd::Limit(QueryLimit::Time);
                        break;
                    }
                    Err(e) => return Err(eval_err(e)),
                }
            }
            ser.finish().map_err(out_err)?;
            if format == QueryFormat::Csv || format == QueryFormat::Tsv {
                // the CSV and TSV serializers end each row with a line break already
                out.flush().map_err(out_err)?;
            } else {
                writeln!(out).map_err(out_err)?;
            }
        }
        QueryResults::Graph(triples) => {
            let mut n = 0u64;
            let mut triples = triples.into_iter();
            let first = triples.next();
            let triples = first.into_iter().chain(triples);
            let mut w = super::query::graph_serializer(format, prefixes).for_writer(&mut *out);
            for t in triples {
                if stopped() {
                    end = QueryEnd::Limit(QueryLimit::Time);
                    break;
                }
                match t {
                    Ok(t) => {
                        if n >= limits.max_rows {
                            end = QueryEnd::Limit(QueryLimit::Rows);
                            break;
                        }
                        n += 1;
                        w.serialize_triple(&t).map_err(out_err)?;
                    }
                    Err(e) if is_cancel(&e) => {
                        end = QueryEnd::Limit(QueryLimit::Time);
                        break;
                    }
                    Err(e) => return Err(eval_err(e)),
                }
            }
            w.finish().map_err(out_err)?;
            if matches!(
                format,
                QueryFormat::Json | QueryFormat::JsonLd | QueryFormat::Xml | QueryFormat::RdfXml
            ) {
                // the JSON-LD and RDF/XML serializers end without a line break
                writeln!(out).map_err(out_err)?;
            }
        }
    }
    out.flush().map_err(out_err)?;
    Ok(end)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pre_scan_skips_strings_iris_and_comments() {
        let ok = format!(
            "SELECT * WHERE {{ ?s ?p \"{}\" . ?s <http://e/{}> ?o # {}\n FILTER(?o < 3) }}",
            "{".repeat(1000),
            "(((",
            "(".repeat(1000)
        );
        assert!(check_shape(&ok).is_ok());
        let long = format!("ASK {{ ?s ?p '''{}''' }}", "{'".repeat(500));
        assert!(check_shape(&long).is_ok());
        let deep = format!("ASK {}{}", "{".repeat(200), "}".repeat(200));
        match check_shape(&deep) {
            Err(KbError::QueryShape { loc, message }) => {
                assert_eq!((loc.line, loc.column), (1, 5 + MAX_QUERY_NESTING));
                assert!(message.contains("128"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        // `<` as an operator followed by an IRI-like run ending in `(`
        let lt = format!(
            "ASK {{ FILTER({}1{}) }}",
            "(1 < ".repeat(200),
            ")".repeat(200)
        );
        assert!(check_shape(&lt).is_err());
    }
}
