//! Reading RDF files into quads, with every syntax error located and every file its
//! own named graph (so a fact's graph says which file it came from).

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use oxigraph::io::{RdfFormat, RdfParser};
use oxigraph::model::{GraphName, NamedNode, NamedOrBlankNode, Quad, Term};
use oxigraph::store::Store;

use super::{DEFAULT_MAX_FILE_SIZE, KnowledgeBase, SourceInfo};
use crate::diag::{Diagnostic, Location};
use crate::fxhash::FxHashMap;
use crate::vocab;

/// The role a file plays; the term check treats all alike, the summary counts them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Ontology,
    Kb,
    User,
}

/// What we keep of one parsed RDF file (its quads go straight to the store).
#[derive(Debug, Clone)]
pub struct ParsedFile {
    /// The path as the user gave it (or relative to the home), for messages.
    pub display: String,
    pub path: PathBuf,
    pub graph: NamedNode,
    pub role: Role,
    pub triples: usize,
    /// Prefixes the file declares (for locating a term in its text).
    pub prefixes: Vec<(String, String)>,
    pub text: String,
    /// Watched IRIs (`asm:`, `kb:`) this file uses as predicate, object or datatype.
    pub used: HashSet<String>,
    /// Watched IRIs this file declares (uses as a subject).
    pub declared: HashSet<String>,
    /// Read from a SPARQL endpoint (`--kb-endpoint`): no file, no lines.
    pub remote: bool,
}

/// Files of one folder (or the file itself) with an RDF extension, sorted by name.
pub fn rdf_files(path: &Path) -> Result<Vec<PathBuf>, Diagnostic> {
    let meta = std::fs::metadata(path).map_err(|e| {
        Diagnostic::error("io", format!("cannot read {}: {e}", path.display()))
            .hint("check the path given with --kb or --home")
    })?;
    if !meta.is_dir() {
        // a file, or a device or FIFO given by name (read bounded like a file)
        return Ok(vec![path.to_path_buf()]);
    }
    let mut out = Vec::new();
    let entries = std::fs::read_dir(path)
        .map_err(|e| Diagnostic::error("io", format!("cannot list {}: {e}", path.display())))?;
    for entry in entries.flatten() {
        let p = entry.path();
        if p.is_file() && rdf_format(&p).is_some() {
            out.push(p);
        }
    }
    out.sort();
    Ok(out)
}

pub fn rdf_format(path: &Path) -> Option<RdfFormat> {
    let ext = path.extension()?.to_str()?;
    match ext {
        "ttl" => Some(RdfFormat::Turtle),
        "nt" => Some(RdfFormat::NTriples),
        "nq" => Some(RdfFormat::NQuads),
        "trig" => Some(RdfFormat::TriG),
        "rdf" | "owl" => Some(RdfFormat::RdfXml),
        _ => None,
    }
}

/// Reads a file whole, refusing files above `max_bytes` before reading them.
pub fn read_bounded(path: &Path, display: &str, max_bytes: u64) -> Result<Vec<u8>, Diagnostic> {
    // a bounded reader: a device or a FIFO (`/dev/zero`) stops at the limit too
    crate::fsio::read_bounded(path, max_bytes).map_err(|e| match e {
        crate::fsio::ReadError::Io(e) => {
            Diagnostic::error("io", format!("cannot read {display}: {e}"))
        }
        crate::fsio::ReadError::TooLarge { len } => Diagnostic::error(
            "file-too-large",
            match len {
                Some(n) => format!("{display} is {n} bytes, more than the limit of {max_bytes}"),
                None => format!(
                    "{display} is more than the limit of {max_bytes} bytes (the read stopped there)"
                ),
            },
        )
        .at(Location::file_only(display))
        .hint("raise the limit with --max-file-size BYTES, or split the file"),
    })
}

/// The IRI of the named graph that holds one file's triples.
pub fn file_graph(path: &Path) -> NamedNode {
    let abs = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    let mut iri = String::from("file://");
    for c in abs.to_string_lossy().chars() {
        match c {
            ' ' => iri.push_str("%20"),
            '<' | '>' | '"' | '{' | '}' | '|' | '\\' | '^' | '`' => {
                iri.push_str(&format!("%{:02X}", c as u32))
            }
            c => iri.push(c),
        }
    }
    NamedNode::new(iri).unwrap_or_else(|_| NamedNode::new_unchecked("file:///unnamed"))
}

/// Parses one RDF file, handing each quad to `sink`. All syntax errors the parser
/// reports are returned (the Turtle parser resynchronises after an error, so several
/// can be found in one file). `watched` says which IRIs the term check follows.
pub fn parse_file(
    path: &Path,
    display: &str,
    role: Role,
    max_bytes: u64,
    watched: &dyn Fn(&str) -> bool,
    sink: &mut dyn FnMut(Quad),
) -> Result<ParsedFile, Vec<Diagnostic>> {
    let bytes = read_bounded(path, display, max_bytes).map_err(|d| vec![d])?;
    parse_bytes(&bytes, path, display, role, watched, sink)
}

/// [`parse_file`] on bytes already in memory: `path` gives the format (by its
/// extension, Turtle by default) and the graph; nothing is read from it.
pub fn parse_bytes(
    bytes: &[u8],
    path: &Path,
    display: &str,
    role: Role,
    watched: &dyn Fn(&str) -> bool,
    sink: &mut dyn FnMut(Quad),
) -> Result<ParsedFile, Vec<Diagnostic>> {
    let format = rdf_format(path).unwrap_or(RdfFormat::Turtle);
    parse_in_graph(
        bytes,
        format,
        file_graph(path),
        path,
        display,
        role,
        watched,
        sink,
    )
}

/// Parses a graph an endpoint sent (N-Triples) into its own named graph.
pub fn parse_remote(
    r: &super::RemoteGraph,
    watched: &dyn Fn(&str) -> bool,
    sink: &mut dyn FnMut(Quad),
) -> Result<ParsedFile, Vec<Diagnostic>> {
    let graph = NamedNode::new(r.graph.clone()).map_err(|e| {
        vec![
            Diagnostic::error(
                "io",
                format!(
                    "the store at {} names a graph that is not an IRI: {e}",
                    r.endpoint
                ),
            )
            .hint("name the graphs with --kb-graph IRI"),
        ]
    })?;
    let shown = r.display();
    let role = if r
        .graph
        .starts_with(&format!("{}ontology/", vocab::SHIPPED_GRAPH_BASE))
    {
        Role::Ontology
    } else if r
        .graph
        .starts_with(&format!("{}kb/", vocab::SHIPPED_GRAPH_BASE))
    {
        Role::Kb
    } else {
        Role::User
    };
    let mut p = parse_in_graph(
        &r.ntriples,
        RdfFormat::NTriples,
        graph,
        Path::new(""),
        &shown,
        role,
        watched,
        sink,
    )
    .map_err(|ds| {
        // the store's answer, not the user's Turtle, failed to parse
        ds.into_iter()
            .take(1)
            .map(|d| {
                let at = d
                    .location
                    .as_ref()
                    .map(|l| format!(" (line {})", l.line))
                    .unwrap_or_default();
                Diagnostic::error(
                    "io",
                    format!(
                        "the store at {} sent graph <{}> as N-Triples that do not parse{at}: {}",
                        r.endpoint, r.graph, d.message
                    ),
                )
                .hint("check that --kb-endpoint names a SPARQL 1.1 query endpoint")
            })
            .collect::<Vec<_>>()
    })?;
    p.remote = true;
    Ok(p)
}

/// Parses `bytes` of `format` into the named graph `graph`.
#[allow(clippy::too_many_arguments)]
fn parse_in_graph(
    bytes: &[u8],
    format: RdfFormat,
    graph: NamedNode,
    path: &Path,
    display: &str,
    role: Role,
    watched: &dyn Fn(&str) -> bool,
    sink: &mut dyn FnMut(Quad),
) -> Result<ParsedFile, Vec<Diagnostic>> {
    let base = graph.as_str().to_string();
    let parser = RdfParser::from_format(format)
        .rename_blank_nodes()
        .with_default_graph(GraphName::NamedNode(graph.clone()));
    let parser = match parser.clone().with_base_iri(base) {
        Ok(p) => p,
        Err(_) => parser,
    };
    let mut errors = Vec::new();
    let mut used = HashSet::new();
    let mut declared = HashSet::new();
    let mut triples = 0usize;
    let mut it = parser.for_slice(bytes);
    for q in it.by_ref() {
        match q {
            Ok(q) => {
                if let NamedOrBlankNode::NamedNode(s) = &q.subject
                    && watched(s.as_str())
                    && !declared.contains(s.as_str())
                {
                    declared.insert(s.as_str().to_string());
                }
                let object = match &q.object {
                    Term::NamedNode(o) => Some(o.as_str()),
                    Term::Literal(l) => Some(l.datatype().as_str()),
                    _ => None,
                };
                for iri in [Some(q.predicate.as_str()), object].into_iter().flatten() {
                    if watched(iri) && !used.contains(iri) {
                        used.insert(iri.to_string());
                    }
                }
                triples += 1;
                sink(q);
            }
            Err(e) => {
                errors.push(syntax_error(&e, display).hint(
                    "fix the Turtle at this position (a missing `.`, `;` or `>`, an undeclared prefix)",
                ));
                if errors.len() >= 50 {
                    break;
                }
            }
        }
    }
    let prefixes = it
        .prefixes()
        .map(|(p, iri)| (p.to_string(), iri.to_string()))
        .collect();
    if !errors.is_empty() {
        return Err(errors);
    }
    let text = String::from_utf8_lossy(bytes).into_owned();
    Ok(ParsedFile {
        display: display.to_string(),
        path: path.to_path_buf(),
        graph,
        role,
        triples,
        prefixes,
        text,
        used,
        declared,
        remote: false,
    })
}

/// The shipped ontology and KB parsed once, to load many in-memory user texts next to
/// them without reading the files again (the fuzz target of the `check` path).
pub struct Preloaded {
    home: PathBuf,
    files: Vec<ParsedFile>,
    quads: Vec<Quad>,
    shapes: Option<super::shacl::Shapes>,
}

impl Preloaded {
    /// Parses `home/ontology` and `home/kb`, as [`KnowledgeBase::load`] does.
    pub fn new(home: &Path) -> Result<Preloaded, Vec<Diagnostic>> {
        let watched = |iri: &str| iri.starts_with(vocab::ASM) || iri.starts_with(vocab::KB);
        let (mut files, mut quads, mut errors) = (Vec::new(), Vec::new(), Vec::new());
        for (dir, role) in [("ontology", Role::Ontology), ("kb", Role::Kb)] {
            for f in rdf_files(&home.join(dir)).map_err(|d| vec![d])? {
                let shown = super::display_path(&f, home);
                let mut sink = |q: Quad| quads.push(q);
                match parse_file(&f, &shown, role, DEFAULT_MAX_FILE_SIZE, &watched, &mut sink) {
                    Ok(p) => files.push(p),
                    Err(ds) => errors.extend(ds),
                }
            }
        }
        if !errors.is_empty() {
            return Err(errors);
        }
        let shapes = super::shacl::Shapes::shipped(home)?;
        Ok(Preloaded {
            home: home.to_path_buf(),
            files,
            quads,
            shapes,
        })
    }

    /// Loads `bytes` as the user file `display` (as `--kb display` would, Turtle unless
    /// its extension says otherwise) together with the preloaded files: the same
    /// result and diagnostics as [`KnowledgeBase::load`]. No size limit is applied.
    pub fn load_user_text(
        &self,
        display: &str,
        bytes: &[u8],
    ) -> Result<(KnowledgeBase, Vec<Diagnostic>), Vec<Diagnostic>> {
        let watched = |iri: &str| iri.starts_with(vocab::ASM) || iri.starts_with(vocab::KB);
        let mut quads = Vec::new();
        let path = Path::new(display);
        let user = parse_bytes(bytes, path, display, Role::User, &watched, &mut |q| {
            quads.push(q)
        })?;
        let mut parsed = self.files.clone();
        parsed.push(user);
        let errors = super::check_terms(&parsed);
        if !errors.is_empty() {
            return Err(errors);
        }
        let store = Store::new().map_err(|e| vec![Diagnostic::error("kb", e.to_string())])?;
        super::bulk_insert(&store, self.quads.iter().cloned().chain(quads))
            .map_err(|e| vec![Diagnostic::from(&e)])?;
        let warnings = super::validate(self.shapes.as_ref(), &store, &parsed)?;
        let mut sources = Vec::new();
        let mut prefixes: Vec<(String, String)> = Vec::new();
        let mut turtle = FxHashMap::default();
        for p in parsed {
            turtle.insert(
                p.display.clone(),
                std::sync::Arc::new(super::turtle_lines::LazyIndex::new(
                    p.text,
                    p.prefixes.clone(),
                )),
            );
            for (name, ns) in &p.prefixes {
                if !prefixes.iter().any(|(n, _)| n == name) {
                    prefixes.push((name.clone(), ns.clone()));
                }
            }
            sources.push(SourceInfo {
                display: p.display,
                graph: p.graph.as_str().to_string(),
                role: p.role,
                triples: p.triples,
            });
        }
        let kb = KnowledgeBase {
            store,
            deferred: Default::default(),
            sources,
            mission: None,
            provenance: Default::default(),
            prefixes,
            home: self.home.clone(),
            turtle,
        };
        Ok((kb, warnings))
    }
}

/// An RDF syntax error as a diagnostic at its position in `display` (oxttl's message
/// without the position it starts with, which the location gives).
pub(super) fn syntax_error(e: &oxigraph::io::RdfSyntaxError, display: &str) -> Diagnostic {
    let loc = match e.location() {
        Some(r) => Location::new(
            display,
            r.start.line as usize + 1,
            r.start.column as usize + 1,
        ),
        None => Location::file_only(display),
    };
    let msg = strip_position_prefix(&e.to_string());
    Diagnostic::error("rdf-syntax", format!("RDF syntax: {msg}")).at(loc)
}

fn strip_position_prefix(msg: &str) -> String {
    // Messages look like "Parser error at line 3 column 5: ..." or "error at 3:5: ...".
    if let Some(idx) = msg.find(": ") {
        let head = &msg[..idx];
        if head.contains("line") || head.chars().any(|c| c.is_ascii_digit()) && head.len() < 40 {
            return msg[idx + 2..].to_string();
        }
    }
    msg.to_string()
}

/// Finds where `iri` is first written in a Turtle text: as `<iri>` or as `prefix:local`.
pub fn locate_term(text: &str, prefixes: &[(String, String)], iri: &str) -> Option<(usize, usize)> {
    let mut needles = vec![format!("<{iri}>")];
    for (p, ns) in prefixes {
        if let Some(local) = iri.strip_prefix(ns.as_str()) {
            needles.push(format!("{p}:{local}"));
        }
    }
    for (lineno, line) in text.lines().enumerate() {
        for n in &needles {
            let mut from = 0;
            while let Some(i) = line[from..].find(n.as_str()) {
                let start = from + i;
                let end = start + n.len();
                let before_ok = start == 0
                    || !line[..start]
                        .chars()
                        .next_back()
                        .is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':');
                let after_ok = !line[end..]
                    .chars()
                    .next()
                    .is_some_and(|c| c.is_alphanumeric() || c == '_' || c == '-');
                if before_ok && after_ok {
                    return Some((lineno + 1, line[..start].chars().count() + 1));
                }
                from = end;
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locate_prefixed_and_full_terms() {
        let text = "@prefix asm: <http://x#> .\nkb:a a asm:Screww ;\n  asm:Screw <http://x#Y> .\n";
        let pre = vec![("asm".to_string(), "http://x#".to_string())];
        assert_eq!(locate_term(text, &pre, "http://x#Screww"), Some((2, 8)));
        assert_eq!(locate_term(text, &pre, "http://x#Screw"), Some((3, 3)));
        assert_eq!(locate_term(text, &pre, "http://x#Y"), Some((3, 13)));
    }
}
