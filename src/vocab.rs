//! IRI constants of the asmkb vocabulary (see `docs/VOCABULARY.md`).
//!
//! Only IRIs the Rust code itself must name live here; everything else is data in
//! `ontology/` and `kb/`.

/// The ontology namespace (`asm:`).
pub const ASM: &str = "https://w3id.org/asmkb/ontology#";
/// The shipped catalog namespace (`kb:`).
pub const KB: &str = "https://w3id.org/asmkb/kb#";
/// Missions live under this base: `MISSION_BASE + name` is the mission's named graph and
/// `MISSION_BASE + name + "#"` the namespace of its parts and attachments.
pub const MISSION_BASE: &str = "https://w3id.org/asmkb/mission/";
/// The named graph of triples derived by the rules.
pub const INFERRED_GRAPH: &str = "https://w3id.org/asmkb/graph/inferred";
/// `asmkb kb push` names a shipped file's graph `SHIPPED_GRAPH_BASE + its path under
/// the home` (`.../graph/ontology/core.ttl`), the same on every machine.
pub const SHIPPED_GRAPH_BASE: &str = "https://w3id.org/asmkb/graph/";
/// Recorded episodes live in graphs under this base (docs/STORE.md).
pub const EPISODE_BASE: &str = "https://w3id.org/asmkb/episode/";

pub const RDF: &str = "http://www.w3.org/1999/02/22-rdf-syntax-ns#";
pub const RDFS: &str = "http://www.w3.org/2000/01/rdf-schema#";
pub const OWL: &str = "http://www.w3.org/2002/07/owl#";
pub const XSD: &str = "http://www.w3.org/2001/XMLSchema#";

pub const RDF_TYPE: &str = "http://www.w3.org/1999/02/22-rdf-syntax-ns#type";
pub const RDFS_SUBCLASS_OF: &str = "http://www.w3.org/2000/01/rdf-schema#subClassOf";
pub const RDFS_LABEL: &str = "http://www.w3.org/2000/01/rdf-schema#label";

/// The prefixes predeclared for SPARQL queries, rule files and printed output.
pub const PREFIXES: &[(&str, &str)] = &[
    ("asm", ASM),
    ("kb", KB),
    ("rdf", RDF),
    ("rdfs", RDFS),
    ("owl", OWL),
    ("xsd", XSD),
];

/// `asm:` + local name.
pub fn asm(local: &str) -> String {
    format!("{ASM}{local}")
}

/// The named graph of a mission.
pub fn mission_graph(name: &str) -> String {
    format!("{MISSION_BASE}{name}")
}

/// The namespace of a mission's elements (`m:` in queries).
pub fn mission_ns(name: &str) -> String {
    format!("{MISSION_BASE}{name}#")
}

/// Shortens an IRI with the predeclared prefixes (and `m:` for `mission_ns`), or
/// returns it in angle brackets.
pub fn compact(iri: &str, mission_ns: Option<&str>) -> String {
    if let Some(ns) = mission_ns
        && let Some(local) = iri.strip_prefix(ns)
        && is_pn_local(local)
    {
        return format!("m:{local}");
    }
    for (p, ns) in PREFIXES {
        if let Some(local) = iri.strip_prefix(ns)
            && is_pn_local(local)
        {
            return format!("{p}:{local}");
        }
    }
    format!("<{iri}>")
}

fn is_pn_local(s: &str) -> bool {
    !s.is_empty()
        && !s.ends_with('.')
        && s.chars()
            .all(|c| c.is_alphanumeric() || c == '_' || c == '-' || c == '.')
        && !s.starts_with('-')
        && !s.starts_with('.')
}
