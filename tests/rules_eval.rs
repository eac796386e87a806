//! End-to-end evaluation through the library API: a large transitive closure, the
//! shipped `rules/rdfs.dl`, and proofs on them.

use asmkb::rules::{
    ASM, Database, KB, Limits, Origin, Pred, Program, RDF, RDFS, Source, Term, evaluate,
};
use std::time::Instant;

const TC: &str = "path(?x,?y) :- edge(?x,?y).\npath(?x,?z) :- path(?x,?y), edge(?y,?z).\n";

fn chain(n: i64) -> Database {
    let mut db = Database::new();
    let o = db.add_origin(Origin {
        file: "chain".into(),
        line: None,
    });
    for i in 0..n - 1 {
        db.add(&Pred::name("edge"), &[Term::Int(i), Term::Int(i + 1)], o);
    }
    db
}

#[test]
fn transitive_closure_of_a_1000_chain() {
    let program = Program::parse(&[Source::new("tc.dl", TC)]).unwrap();
    let start = Instant::now();
    let model = evaluate(&program, chain(1001), &Limits::default()).unwrap();
    let eval = start.elapsed();
    // 1001 nodes, 1000 edges: 1000 * 1001 / 2 paths.
    assert_eq!(model.count(&Pred::name("path")), 500_500);
    let path = Pred::name("path");
    assert!(model.contains(&path, &[Term::Int(0), Term::Int(1000)]));
    assert!(!model.contains(&path, &[Term::Int(1000), Term::Int(0)]));
    let start = Instant::now();
    let proof = model
        .explain(&path, &[Term::Int(0), Term::Int(1000)])
        .unwrap();
    let explain = start.elapsed();
    assert_eq!(proof.depth(), 1001);
    assert_eq!(proof.size(), 2000);
    // Deep proofs convert and print without exhausting the stack.
    let value = proof.to_json();
    assert_eq!(value["premises"][0]["premises"][0]["fact"], "path(0, 998)");
    let json = proof.to_json_string();
    assert_eq!(json.matches("\"fact\":").count(), 2000);
    assert!(json.starts_with(
        "{\"absent\":[],\"checks\":[],\"fact\":\"path(0, 1000)\",\"origin\":null,\"premises\":[{"
    ));
    assert!(proof.to_string().lines().count() == 2000);
    // On a shallow proof the text is exactly serde_json's.
    let shallow = model.explain(&path, &[Term::Int(5), Term::Int(9)]).unwrap();
    assert_eq!(
        shallow.to_json_string(),
        serde_json::to_string(&shallow.to_json()).unwrap()
    );
    eprintln!(
        "tc chain: evaluate {eval:?}, explain {explain:?}, {:?}",
        model.stats()
    );
}

#[test]
fn rdfs_infers_subclass_typing() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/rules/rdfs.dl")).unwrap();
    let program = Program::parse(&[Source::new("rules/rdfs.dl", text)]).unwrap();
    let mut db = Database::new();
    let o = db.add_origin(Origin {
        file: "kb/catalog.ttl".into(),
        line: Some(7),
    });
    let asm = |l: &str| Term::iri(&format!("{ASM}{l}"));
    let sub = format!("{RDFS}subClassOf");
    let ty = format!("{RDF}type");
    db.add_triple(asm("SetScrew"), &sub, asm("Screw"), o);
    db.add_triple(asm("Screw"), &sub, asm("Fastener"), o);
    db.add_triple(asm("Fastener"), &sub, asm("Part"), o);
    db.add_triple(Term::iri(&format!("{KB}screw0")), &sub, asm("SetScrew"), o);
    let pb = Term::iri("https://w3id.org/asmkb/mission/paper-example#pB");
    db.add_triple(pb.clone(), &ty, Term::iri(&format!("{KB}screw0")), o);
    let sp = format!("{RDFS}subPropertyOf");
    db.add_triple(asm("a"), &sp, asm("b"), o);
    db.add_triple(asm("b"), &sp, asm("c"), o);
    let model = evaluate(&program, db, &Limits::default()).unwrap();
    let type_ = Pred::iri(&ty);
    for class in ["SetScrew", "Screw", "Fastener", "Part"] {
        assert!(model.contains(&type_, &[pb.clone(), asm(class)]), "{class}");
    }
    assert!(!model.contains(&type_, &[pb.clone(), asm("Plate")]));
    assert!(model.contains(
        &Pred::iri(&sub),
        &[Term::iri(&format!("{KB}screw0")), asm("Part")]
    ));
    assert!(model.contains(&Pred::iri(&sp), &[asm("a"), asm("c")]));
    // Derived triples: 4 types + 6 subclass + 1 subproperty.
    assert_eq!(model.derived_triples().count(), 4 + 6 + 1);
    let proof = model.explain(&type_, &[pb, asm("Part")]).unwrap();
    assert_eq!(proof.rule.as_ref().unwrap().name, "type-inheritance");
    assert_eq!(proof.rule.as_ref().unwrap().file, "rules/rdfs.dl");
    let text = proof.to_string();
    assert!(text.contains("(fact, kb/catalog.ttl:7)"), "{text}");
    assert!(
        text.starts_with("rdf:type(<https://w3id.org/asmkb/mission/paper-example#pB>, asm:Part)"),
        "{text}"
    );
}
