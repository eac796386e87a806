//! RDF going to and coming from a SPARQL store (`crate::store` carries the bytes): a
//! Turtle file as N-Triples for `kb push`, the inferred graph for `--write-inferred`,
//! and SPARQL over a recorded-episodes file (`--episodes FILE.ttl`).

use std::path::Path;

use oxigraph::io::{RdfFormat, RdfParser};
use oxigraph::model::{GraphNameRef, NamedNode, Quad};
use oxigraph::store::Store;

use super::{KbError, KnowledgeBase, store_err};
use crate::diag::Diagnostic;

/// One file's triples as N-Triples, relative IRIs resolved against `base` (its graph's
/// stable IRI, never a local path); (text, triples). Syntax errors are located.
pub fn file_to_ntriples(
    path: &Path,
    display: &str,
    base: &str,
    max_bytes: u64,
) -> Result<(String, usize), Vec<Diagnostic>> {
    let bytes = super::load::read_bounded(path, display, max_bytes).map_err(|d| vec![d])?;
    let format = super::load::rdf_format(path).unwrap_or(RdfFormat::Turtle);
    let mut parser = RdfParser::from_format(format);
    if let Ok(p) = parser.clone().with_base_iri(base) {
        parser = p;
    }
    let mut out = String::new();
    let mut n = 0usize;
    let mut errors = Vec::new();
    for q in parser.for_slice(&bytes) {
        match q {
            Ok(q) => {
                // a quad format's own graphs are flattened into the pushed graph
                out += &format!("{} {} {} .\n", q.subject, q.predicate, q.object);
                n += 1;
            }
            Err(e) => {
                errors.push(
                    super::load::syntax_error(&e, display)
                        .hint("fix the Turtle at this position before pushing it"),
                );
                if errors.len() >= 50 {
                    break;
                }
            }
        }
    }
    if errors.is_empty() {
        Ok((out, n))
    } else {
        Err(errors)
    }
}

impl KnowledgeBase {
    /// The triples of one named graph (the inferred graph included) as N-Triples.
    pub fn graph_ntriples(&self, graph: &str) -> Result<(String, usize), KbError> {
        let g = NamedNode::new(graph).map_err(store_err)?;
        let store = self.store()?;
        let mut out = String::new();
        let mut n = 0;
        for q in
            store.quads_for_pattern(None, None, None, Some(GraphNameRef::NamedNode(g.as_ref())))
        {
            let q = q.map_err(store_err)?;
            out += &format!("{} {} {} .\n", q.subject, q.predicate, q.object);
            n += 1;
        }
        Ok((out, n))
    }
}

/// A file of recorded episodes (Turtle, as `--record-to FILE` writes), loaded to be
/// queried.
pub struct EpisodeFile {
    store: Store,
}

impl EpisodeFile {
    /// Loads `path` (bounded); syntax errors are located.
    pub fn load(path: &Path, max_bytes: u64) -> Result<EpisodeFile, Vec<Diagnostic>> {
        let display = path.display().to_string();
        let bytes = super::load::read_bounded(path, &display, max_bytes).map_err(|d| vec![d])?;
        let format = super::load::rdf_format(path).unwrap_or(RdfFormat::Turtle);
        // a file's triples sit in one named graph, as a store's episodes sit in theirs,
        // so one query (`GRAPH ?g { ... }`) reads both
        let graph = NamedNode::new_unchecked("urn:asmkb:episodes-file");
        let store = Store::new().map_err(|e| vec![Diagnostic::error("kb", e.to_string())])?;
        let mut quads: Vec<Quad> = Vec::new();
        let mut errors = Vec::new();
        let parser = RdfParser::from_format(format).with_default_graph(graph);
        for q in parser.for_slice(&bytes) {
            match q {
                Ok(q) => quads.push(q),
                Err(e) => {
                    errors.push(
                        super::load::syntax_error(&e, &display)
                            .hint("--episodes takes a file `--record-to FILE.ttl` wrote"),
                    );
                    break;
                }
            }
        }
        if !errors.is_empty() {
            return Err(errors);
        }
        super::bulk_insert(&store, quads).map_err(|e| vec![Diagnostic::from(&e)])?;
        Ok(EpisodeFile { store })
    }

    /// Runs a SELECT; each row's values as text, by variable.
    pub fn select_rows(
        &self,
        q: &str,
    ) -> Result<Vec<std::collections::BTreeMap<String, String>>, KbError> {
        let answer = super::query::run(&self.store, q, None)?;
        let super::QueryAnswer::Solutions {
            variables: vars,
            rows,
        } = answer
        else {
            return Ok(Vec::new());
        };
        Ok(rows
            .into_iter()
            .map(|row| {
                vars.iter()
                    .zip(row)
                    .filter_map(|(v, t)| {
                        let t = t?;
                        let text = match t {
                            oxigraph::model::Term::NamedNode(n) => n.as_str().to_string(),
                            oxigraph::model::Term::Literal(l) => l.value().to_string(),
                            other => other.to_string(),
                        };
                        Some((v.to_string(), text))
                    })
                    .collect()
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    /// A syntax error of a file to push is located at its line and column, with
    /// oxttl's message and no second position in it (as the loader reports it), and
    /// nothing is returned to push.
    #[test]
    fn a_file_to_push_with_a_syntax_error_is_located() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.ttl");
        std::fs::write(
            &path,
            "@prefix ex: <http://example.org/> .\nex:a ex:b ex:c .\nex:d ex:e \"open .\n",
        )
        .unwrap();
        let Err(errors) =
            super::file_to_ntriples(&path, "bad.ttl", "http://example.org/g", 1 << 20)
        else {
            panic!("a broken file converted");
        };
        let text = errors[0].to_string();
        assert!(text.starts_with("bad.ttl:3:"), "{text}");
        assert!(text.contains("error[rdf-syntax]: RDF syntax: "), "{text}");
        assert!(!text.contains("line 3"), "one position only: {text}");
        assert!(text.contains("before pushing it"), "{text}");
        let good = dir.path().join("good.ttl");
        std::fs::write(&good, "<http://example.org/a> <http://example.org/b> 1 .\n").unwrap();
        let (nt, n) =
            super::file_to_ntriples(&good, "good.ttl", "http://example.org/g", 1 << 20).unwrap();
        assert_eq!(n, 1);
        assert!(
            nt.starts_with("<http://example.org/a> <http://example.org/b> "),
            "{nt}"
        );
    }
}
