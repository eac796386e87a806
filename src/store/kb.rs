//! The KB read from SPARQL endpoints (`--kb-endpoint URL`, `--kb-graph IRI`): each
//! named graph fetched with a `CONSTRUCT` over `GRAPH <g>` (so graph names survive), as
//! N-Triples, once per process for the same flags (a snapshot: every load of a
//! long-lived server or an evaluation sees the same graphs).

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use super::{Endpoint, iri_ref};
use crate::diag::Diagnostic;
use crate::kb::RemoteGraph;
use crate::vocab;

type Snapshot = Result<Vec<RemoteGraph>, Vec<Diagnostic>>;

/// Where the KB's remote graphs come from, and the snapshot read.
#[derive(Clone, Debug, Default)]
pub struct RemoteKb {
    /// Query endpoints' URLs (`--kb-endpoint`, repeatable).
    pub endpoints: Vec<String>,
    /// The graphs to read (`--kb-graph`); empty: every named graph except recorded
    /// episodes and the inferred graph.
    pub graphs: Vec<String>,
}

/// The snapshots read in this process, by (endpoints, graphs): every workspace built
/// from the same flags (a retyped pipeline's included) sees the same graphs.
static SNAPSHOTS: OnceLock<Mutex<SnapshotCache>> = OnceLock::new();
type SnapshotCache = HashMap<(Vec<String>, Vec<String>), Arc<OnceLock<Snapshot>>>;

impl RemoteKb {
    pub fn new(endpoints: Vec<String>, graphs: Vec<String>) -> RemoteKb {
        RemoteKb { endpoints, graphs }
    }

    /// The graphs, read on the first call and kept.
    pub fn graphs(&self) -> Snapshot {
        if self.endpoints.is_empty() {
            return Ok(Vec::new());
        }
        let cell = {
            let mut cache = SNAPSHOTS
                .get_or_init(Default::default)
                .lock()
                .unwrap_or_else(|e| e.into_inner());
            cache
                .entry((self.endpoints.clone(), self.graphs.clone()))
                .or_default()
                .clone()
        };
        cell.get_or_init(|| self.fetch()).clone()
    }

    fn fetch(&self) -> Snapshot {
        let mut out = Vec::new();
        let mut errors = Vec::new();
        for g in &self.graphs {
            if iri_ref(g).is_none() {
                errors.push(
                    Diagnostic::error("usage", format!("--kb-graph `{}` is not an IRI", crate::diag::escape(g)))
                        .hint("give the graph's absolute IRI, e.g. --kb-graph https://w3id.org/asmkb/graph/kb/catalog.ttl"),
                );
            }
        }
        if !errors.is_empty() {
            return Err(errors);
        }
        for url in &self.endpoints {
            let ep = match Endpoint::new(url, "--kb-endpoint") {
                Ok(e) => e,
                Err(d) => {
                    errors.push(d);
                    continue;
                }
            };
            match read_graphs(&ep, &self.graphs) {
                Ok(gs) => out.extend(gs),
                Err(d) => errors.push(d),
            }
        }
        if errors.is_empty() {
            Ok(out)
        } else {
            Err(errors)
        }
    }
}

/// Whether a graph of the store is knowledge (not a recorded episode, not a copy of
/// the inferred graph).
pub fn is_kb_graph(g: &str) -> bool {
    !g.starts_with(vocab::EPISODE_BASE) && g != vocab::INFERRED_GRAPH
}

/// Reads `graphs` (or every KB graph) of one endpoint.
pub fn read_graphs(ep: &Endpoint, graphs: &[String]) -> Result<Vec<RemoteGraph>, Diagnostic> {
    let (all, names): (usize, Vec<String>) = if graphs.is_empty() {
        let all = ep.graphs()?;
        (
            all.len(),
            all.into_iter().filter(|g| is_kb_graph(g)).collect(),
        )
    } else {
        (graphs.len(), graphs.to_vec())
    };
    // a store of episodes only is no error: the shipped files are the KB
    if all == 0 {
        return Err(Diagnostic::error(
            "store-empty",
            format!("the store at {} holds no named graph", ep.shown()),
        )
        .hint("upload the KB first: asmkb kb push --kb-endpoint URL"));
    }
    let mut out = Vec::new();
    for g in names {
        let Some(iri) = iri_ref(&g) else {
            return Err(Diagnostic::error(
                "io",
                format!(
                    "the store at {} names a graph that is not an IRI: `{}`",
                    ep.shown(),
                    crate::diag::escape(&g)
                ),
            ));
        };
        let body = ep.construct(&format!(
            "CONSTRUCT {{ ?s ?p ?o }} WHERE {{ GRAPH {iri} {{ ?s ?p ?o }} }}"
        ))?;
        if body.iter().all(u8::is_ascii_whitespace) {
            let known = ep.graphs().unwrap_or_default();
            return Err(Diagnostic::error(
                "store-empty",
                format!("the store at {} holds no triple in graph <{g}>", ep.shown()),
            )
            .hint(crate::mission::suggest(&g, &known, "the store's graphs")));
        }
        out.push(RemoteGraph {
            graph: g,
            endpoint: ep.shown().to_string(),
            ntriples: Arc::new(body),
        });
    }
    Ok(out)
}
