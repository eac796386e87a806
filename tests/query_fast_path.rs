//! `asmkb query` runs the rules only when the query can see what they derive. The
//! differential test: on the shipped KB alone and with each example, every query of a
//! set (some naming derived predicates, some not) gives the same answer through the
//! fast path (the loaded files alone when the query sees nothing derived) as with the
//! rules always run.

use asmkb::kb::{KnowledgeBase, QueryEnd, QueryFormat, QueryLimits};
use asmkb::workspace::{MissionSource, Workspace};

mod common;
use common::home;

/// (query, whether it sees what reasoning adds, when that is certain).
const QUERIES: &[(&str, Option<bool>)] = &[
    // the files alone answer these
    ("SELECT ?p ?id WHERE { ?p asm:partId ?id }", Some(false)),
    ("SELECT ?s ?l WHERE { ?s rdfs:label ?l }", Some(false)),
    ("ASK { ?a asm:blockedBy ?p }", Some(false)),
    (
        "SELECT ?a (COUNT(?p) AS ?n) WHERE { ?a asm:involves ?p } GROUP BY ?a",
        Some(false),
    ),
    (
        "CONSTRUCT { ?a asm:involves ?p } WHERE { ?a asm:involves ?p }",
        Some(false),
    ),
    (
        "SELECT ?a ?id WHERE { ?a asm:involves/asm:partId ?id OPTIONAL { ?a rdfs:comment ?c } }",
        Some(false),
    ),
    (
        "SELECT ?s WHERE { { ?s asm:partId ?i } UNION { ?s rdfs:label ?l } FILTER(isIRI(?s)) }",
        Some(false),
    ),
    // these see derived facts
    (
        "SELECT ?a ?t WHERE { ?a asm:attachmentType ?t }",
        Some(true),
    ),
    ("SELECT ?x WHERE { ?x a asm:Part }", Some(true)),
    ("SELECT ?a ?b WHERE { ?a asm:mustPrecede ?b }", Some(true)),
    (
        "SELECT (COUNT(*) AS ?n) WHERE { ?s ?p ?o }",
        Some(true), // a variable predicate sees everything
    ),
    (
        "SELECT ?s WHERE { GRAPH <https://w3id.org/asmkb/graph/inferred> { ?s asm:partId ?o } }",
        Some(true),
    ),
    (
        "SELECT ?p WHERE { ?p asm:partId ?id FILTER EXISTS { ?p a ?t } }",
        Some(true),
    ),
    ("SELECT ?s ?o WHERE { ?s !asm:partId ?o }", Some(true)),
    ("DESCRIBE ?p WHERE { ?p asm:partId \"pA\" }", Some(true)),
    ("SELECT ?c ?d WHERE { ?c rdfs:subClassOf+ ?d }", None),
    ("SELECT ?f ?d WHERE { ?f asm:diameter ?d }", Some(true)),
];

fn answer(kb: &KnowledgeBase, q: &str, graph: bool) -> Vec<String> {
    let mut out = Vec::new();
    let format = if graph {
        QueryFormat::NTriples
    } else {
        QueryFormat::Csv
    };
    let end = kb
        .query_streamed(q, format, &QueryLimits::default(), &mut out)
        .unwrap_or_else(|e| panic!("{q}: {e}"));
    assert_eq!(end, QueryEnd::Complete, "{q}");
    // blank nodes are named anew at each load; rows come in the store's order
    let text = String::from_utf8(out).unwrap();
    let mut lines: Vec<String> = text
        .lines()
        .map(|l| {
            l.split(' ')
                .map(|w| if w.starts_with("_:") { "_:b" } else { w })
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect();
    lines.sort();
    lines
}

#[test]
fn the_fast_path_answers_as_always_reasoning_does() {
    let root = home();
    let ws = Workspace::shipped(&root);
    let mut fast = 0;
    let mut differs = 0;
    for mission in [
        None,
        Some("examples/paper-example.yaml"),
        Some("examples/wrs2020-belt-drive.yaml"),
    ] {
        let path = mission.map(|m| root.join(m));
        let source = || path.as_deref().map(MissionSource::File);
        let (plain, _, program) = ws
            .load_with_program(source())
            .unwrap_or_else(|_| panic!("{mission:?} loads"));
        let reasoned = ws
            .reason(source())
            .unwrap_or_else(|_| panic!("{mission:?} reasons"))
            .kb;
        for (q, expected) in QUERIES {
            let scope = plain.query_scope(q, &program).unwrap();
            if let Some(e) = expected {
                assert_eq!(scope.sees_derived, *e, "{q}");
            }
            let graph = q.starts_with("CONSTRUCT") || q.starts_with("DESCRIBE");
            let always = answer(&reasoned, q, graph);
            let unreasoned = answer(&plain, q, graph);
            if scope.sees_derived {
                differs += usize::from(unreasoned != always);
            } else {
                fast += 1;
                assert_eq!(unreasoned, always, "{mission:?}: {q}");
            }
        }
    }
    assert!(fast >= 20, "the fast path was taken {fast} times");
    // the comparison can tell: what the rules derive changes these answers
    assert!(differs >= 8, "reasoning changed {differs} answers");
}
