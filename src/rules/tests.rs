//! Unit tests of evaluation and proofs through the public API.

use super::*;

fn program(text: &str) -> Program {
    match Program::parse(&[Source::new("t.dl", text)]) {
        Ok(p) => p,
        Err(e) => panic!("{e:#?}"),
    }
}

fn run(text: &str) -> Model {
    run_db(text, Database::new())
}

fn run_db(text: &str, db: Database) -> Model {
    evaluate(&program(text), db, &Limits::default()).unwrap()
}

fn ints(model: &Model, pred: &str) -> Vec<Vec<i64>> {
    let mut v: Vec<Vec<i64>> = model
        .facts(&Pred::name(pred))
        .into_iter()
        .map(|f| {
            f.into_iter()
                .map(|t| match t {
                    Term::Int(i) => i,
                    other => panic!("not an integer: {other:?}"),
                })
                .collect()
        })
        .collect();
    v.sort();
    v
}

#[test]
fn transitive_closure() {
    let m = run("edge(1,2). edge(2,3). edge(3,4).\n\
                 path(?x,?y) :- edge(?x,?y).\n\
                 path(?x,?z) :- path(?x,?y), edge(?y,?z).");
    assert_eq!(ints(&m, "path").len(), 6);
    assert!(m.contains(&Pred::name("path"), &[Term::Int(1), Term::Int(4)]));
    assert!(!m.contains(&Pred::name("path"), &[Term::Int(4), Term::Int(1)]));
    let s = m.stats();
    assert_eq!(s.base_facts, 3);
    assert_eq!(s.derived_facts, 6);
}

#[test]
fn nonlinear_recursion_and_three_way_joins() {
    let m = run("e(1,2). e(2,3). e(3,4). e(4,5).\n\
                 p(?x,?y) :- e(?x,?y).\n\
                 p(?x,?z) :- p(?x,?y), p(?y,?z).\n\
                 tri(?a,?b,?c) :- e(?a,?b), e(?b,?c), p(?a,?c), ?a < ?c.");
    assert_eq!(ints(&m, "p").len(), 10);
    assert_eq!(
        ints(&m, "tri"),
        vec![vec![1, 2, 3], vec![2, 3, 4], vec![3, 4, 5]]
    );
}

#[test]
fn constants_and_repeated_variables() {
    let m = run("r(1,1,5). r(1,2,6). r(2,2,7). r(3,3,1).\n\
                 same(?x, ?z) :- r(?x, ?x, ?z).\n\
                 one(?z) :- r(1, _, ?z).\n\
                 both(?x) :- same(?x, ?z), r(?x, ?x, ?z), r(?x, _, 7).");
    assert_eq!(ints(&m, "same"), vec![vec![1, 5], vec![2, 7], vec![3, 1]]);
    assert_eq!(ints(&m, "one"), vec![vec![5], vec![6]]);
    assert_eq!(ints(&m, "both"), vec![vec![2]]);
}

#[test]
fn stratified_negation() {
    let m = run(
        "node(1). node(2). node(3). node(4). edge(1,2). edge(2,3).\n\
                 reach(1).\n\
                 reach(?y) :- reach(?x), edge(?x,?y).\n\
                 unreach(?x) :- node(?x), ~reach(?x).\n\
                 lonely(?x) :- node(?x), ~edge(?x, _), ~edge(_, ?x).",
    );
    assert_eq!(ints(&m, "unreach"), vec![vec![4]]);
    assert_eq!(ints(&m, "lonely"), vec![vec![4]]);
    assert_eq!(m.stats().strata, 2);
}

#[test]
fn comparison_operators() {
    let m = run("n(1). n(2). n(3).\n\
                 lt(?x) :- n(?x), ?x < 2.\n le(?x) :- n(?x), ?x <= 2.\n\
                 eq(?x) :- n(?x), ?x = 2.\n ne(?x) :- n(?x), ?x != 2.\n\
                 ge(?x) :- n(?x), ?x >= 2.\n gt(?x) :- n(?x), ?x > 2.\n\
                 dec(?x) :- n(?x), ?x > 1.5, ?x <= 3.0.");
    assert_eq!(ints(&m, "lt"), vec![vec![1]]);
    assert_eq!(ints(&m, "le"), vec![vec![1], vec![2]]);
    assert_eq!(ints(&m, "eq"), vec![vec![2]]);
    assert_eq!(ints(&m, "ne"), vec![vec![1], vec![3]]);
    assert_eq!(ints(&m, "ge"), vec![vec![2], vec![3]]);
    assert_eq!(ints(&m, "gt"), vec![vec![3]]);
    assert_eq!(ints(&m, "dec"), vec![vec![2], vec![3]]);
}

#[test]
fn arithmetic_and_assignment() {
    let m = run("peg(1, 6.0). hole(2, 6.1). hole(3, 5.9). hole(4, 6).\n\
                 fit(?p, ?h, ?gap) :- peg(?p, ?d), hole(?h, ?b), ?gap = ?b - ?d, ?gap >= 0.0.\n\
                 calc(?a, ?b, ?c, ?d, ?e) :- peg(?p, _), ?a = 2 + 3 * 4, ?b = (2 + 3) * 4, ?c = abs(1 - 5),\n\
                      ?d = 7 / 2, ?e = -?a.\n\
                 tight(?h) :- fit(?p, ?h, ?g), ?g < 0.1 + 0.05, ?g > 0.05.");
    let fits = m.facts(&Pred::name("fit"));
    let mut gaps: Vec<String> = fits
        .iter()
        .map(|f| f[2].display(m.prefixes()).to_string())
        .collect();
    gaps.sort();
    assert_eq!(gaps, vec!["0.0", "0.1"]);
    let calc = &m.facts(&Pred::name("calc"))[0];
    assert_eq!(
        calc,
        &vec![
            Term::Int(14),
            Term::Int(20),
            Term::Int(4),
            Term::dec(3.5),
            Term::Int(-14)
        ]
    );
    assert_eq!(m.facts(&Pred::name("tight")), vec![vec![Term::Int(2)]]);
}

#[test]
fn numbers_compare_across_kinds_but_do_not_join() {
    let m = run("a(6). b(6.0).\n\
                 eqn(?x, ?y) :- a(?x), b(?y), ?x = ?y.\n\
                 joined(?x) :- a(?x), b(?x).");
    assert_eq!(m.count(&Pred::name("eqn")), 1);
    assert_eq!(m.count(&Pred::name("joined")), 0);
}

#[test]
fn strings_and_other_terms() {
    let m = run("s(\"abc\"). s(\"abd\"). s(asm:x). s(true).\n\
                 small(?x) :- s(?x), ?x < \"abd\".\n\
                 same(?x) :- s(?x), ?x = asm:x.\n\
                 t(?x) :- s(?x), ?x = true.");
    assert_eq!(
        m.facts(&Pred::name("small")),
        vec![vec![Term::string("abc")]]
    );
    assert_eq!(
        m.facts(&Pred::name("same")),
        vec![vec![Term::iri(&format!("{ASM}x"))]]
    );
    assert_eq!(m.facts(&Pred::name("t")), vec![vec![Term::Bool(true)]]);
}

#[test]
fn rules_without_positive_atoms() {
    let m = run(
        "c(?x) :- ?x = 1 + 1.\n d(5) :- 1 < 2.\n e(5) :- 2 < 1.\n f(1) :- ~c(2).\n g(1) :- ~c(3).",
    );
    assert_eq!(ints(&m, "c"), vec![vec![2]]);
    assert_eq!(ints(&m, "d"), vec![vec![5]]);
    assert!(ints(&m, "e").is_empty());
    assert!(ints(&m, "f").is_empty());
    assert_eq!(ints(&m, "g"), vec![vec![1]]);
}

#[test]
fn wide_relations() {
    let m = run("w(1,2,3,4,5,6). w(1,2,3,4,5,7).\n\
                 v(?f, ?e, ?d, ?c, ?b, ?a) :- w(?a, ?b, ?c, ?d, ?e, ?f), ?f > 6.\n\
                 u(?a) :- v(?a, 5, 4, 3, 2, 1).");
    assert_eq!(m.facts(&Pred::name("v")).len(), 1);
    assert_eq!(ints(&m, "u"), vec![vec![7]]);
}

#[test]
fn triples_and_derived_triples() {
    let mut db = Database::new();
    let o = db.add_origin(Origin {
        file: "kb/catalog.ttl".into(),
        line: Some(3),
    });
    let iri = |l: &str| Term::iri(&format!("{KB}{l}"));
    db.add_triple(
        iri("screw0"),
        &format!("{RDFS}subClassOf"),
        Term::iri(&format!("{ASM}Screw")),
        o,
    );
    db.add_triple(iri("pB"), &format!("{RDF}type"), iri("screw0"), o);
    let m = run_db(
        "rdf:type(?x, ?d) :- rdf:type(?x, ?c), rdfs:subClassOf(?c, ?d).",
        db,
    );
    let derived: Vec<_> = m.derived_triples().collect();
    assert_eq!(derived.len(), 1);
    assert_eq!(derived[0].0, iri("pB"));
    assert_eq!(&*derived[0].1, RDF.to_string() + "type");
    assert_eq!(derived[0].2, Term::iri(&format!("{ASM}Screw")));
    let p = m
        .explain(
            &Pred::iri(&format!("{RDF}type")),
            &[iri("pB"), Term::iri(&format!("{ASM}Screw"))],
        )
        .unwrap();
    assert_eq!(p.fact, "rdf:type(kb:pB, asm:Screw)");
    assert_eq!(p.premises.len(), 2);
    assert_eq!(
        p.premises[0].origin,
        Some(Origin {
            file: "kb/catalog.ttl".into(),
            line: Some(3)
        })
    );
}

#[test]
fn proofs_show_rules_checks_and_absences() {
    let m = run("peg(1, 6.0). hole(2, 6.1). blocked(3).\n\
                 [fit] fit(?p, ?h) :- peg(?p, ?d), hole(?h, ?b), ?gap = ?b - ?d, ?gap >= 0, ~blocked(?h).");
    let p = m
        .explain(&Pred::name("fit"), &[Term::Int(1), Term::Int(2)])
        .unwrap();
    assert_eq!(p.fact, "fit(1, 2)");
    let r = p.rule.as_ref().unwrap();
    assert_eq!(
        (r.name.as_str(), r.file.as_str(), r.line),
        ("fit", "t.dl", 2)
    );
    assert_eq!(p.checks, vec!["6.1 - 6.0 = 0.1", "0.1 >= 0"]);
    assert_eq!(p.absent, vec!["blocked(2)"]);
    assert_eq!(p.premises.len(), 2);
    assert_eq!(
        p.premises[0].origin,
        Some(Origin {
            file: "t.dl".into(),
            line: Some(1)
        })
    );
    let json = p.to_json();
    assert_eq!(json["fact"], "fit(1, 2)");
    assert_eq!(json["rule"]["name"], "fit");
    assert_eq!(json["rule"]["line"], 2);
    assert_eq!(json["origin"], serde_json::Value::Null);
    assert_eq!(json["premises"][0]["origin"]["file"], "t.dl");
    assert_eq!(json["premises"][0]["rule"], serde_json::Value::Null);
    assert_eq!(json["absent"][0], "blocked(2)");
    let text = p.to_string();
    assert!(
        text.starts_with("fit(1, 2)    <- [fit] t.dl:2\n  peg(1, 6.0)    (fact, t.dl:1)\n"),
        "{text}"
    );
    assert!(text.contains("  not blocked(2)    (absent)\n"), "{text}");
    assert!(text.contains("  check 6.1 - 6.0 = 0.1\n"), "{text}");
    assert!(
        m.explain(&Pred::name("fit"), &[Term::Int(2), Term::Int(1)])
            .is_none()
    );
}

#[test]
fn proofs_have_decreasing_heights() {
    let mut text = String::new();
    for i in 0..50 {
        text.push_str(&format!("edge({i},{}).\n", i + 1));
    }
    text.push_str("path(?x,?y) :- edge(?x,?y).\npath(?x,?z) :- path(?x,?y), path(?y,?z).\n");
    let m = run(&text);
    let p = m
        .explain(&Pred::name("path"), &[Term::Int(0), Term::Int(50)])
        .unwrap();
    fn check(m: &Model, p: &Proof) {
        let h = m.height(&p.pred, &p.args).unwrap();
        if p.rule.is_none() {
            assert_eq!(h, 0);
        }
        for q in &p.premises {
            assert!(m.height(&q.pred, &q.args).unwrap() < h);
            check(m, q);
        }
    }
    check(&m, &p);
    // Doubling: logarithmic height.
    assert!(p.depth() <= 8, "depth {}", p.depth());
}

#[test]
fn unnamed_rules_are_named_by_location() {
    let m = run("a(1).\n\nb(?x) :- a(?x).");
    let p = m.explain(&Pred::name("b"), &[Term::Int(1)]).unwrap();
    assert_eq!(p.rule.unwrap().name, "t.dl:3");
}

#[test]
fn limits_stop_unbounded_derivations() {
    let p = program("n(0).\nn(?y) :- n(?x), ?y = ?x + 1.");
    let e = evaluate(
        &p,
        Database::new(),
        &Limits {
            max_facts: 1000,
            timeout: std::time::Duration::from_secs(60),
        },
    )
    .err()
    .unwrap();
    match &e {
        EvalError::TooManyFacts { pred, count, limit } => {
            assert_eq!(pred, "n");
            assert!(*count > 1000);
            assert_eq!(*limit, 1000);
        }
        other => panic!("{other:?}"),
    }
    let d = crate::diag::Diagnostic::from(&e);
    assert_eq!(d.code, "fact-limit");
    assert!(d.hint.unwrap().contains("--max-facts"));
    let e = evaluate(
        &p,
        Database::new(),
        &Limits {
            max_facts: usize::MAX,
            timeout: std::time::Duration::from_millis(200),
        },
    )
    .err()
    .unwrap();
    assert_eq!(e.code(), "timeout");
    assert!(e.to_string().contains("`n`"), "{e}");
    assert!(
        crate::diag::Diagnostic::from(&e)
            .hint
            .unwrap()
            .contains("--timeout")
    );
}

#[test]
fn cross_product_is_stopped_within_a_round() {
    let mut text = String::new();
    for i in 0..2000 {
        text.push_str(&format!("a({i}).\n"));
    }
    text.push_str("pair(?x, ?y) :- a(?x), a(?y).\n");
    let e = evaluate(
        &program(&text),
        Database::new(),
        &Limits {
            max_facts: 10_000,
            timeout: std::time::Duration::from_secs(60),
        },
    )
    .err()
    .unwrap();
    assert!(
        matches!(e, EvalError::TooManyFacts { ref pred, .. } if pred == "pair"),
        "{e:?}"
    );
}

#[test]
fn database_arity_mismatch() {
    let mut db = Database::new();
    let o = db.add_origin(Origin {
        file: "x".into(),
        line: None,
    });
    db.add(&Pred::name("edge"), &[Term::Int(1)], o);
    let e = evaluate(&program("p(?x) :- edge(?x, ?y)."), db, &Limits::default())
        .err()
        .unwrap();
    assert_eq!(e.code(), "arity-mismatch");
}

#[test]
fn parse_fact_round_trips_printed_facts() {
    let m =
        run("q(\"a\\\"b\", 6.0, -2, true, asm:screw).\n p(?a,?b,?c,?d,?e) :- q(?a,?b,?c,?d,?e).");
    let f = &m.facts(&Pred::name("p"))[0];
    let printed = format_fact(&Pred::name("p"), f, m.prefixes());
    assert_eq!(printed, "p(\"a\\\"b\", 6.0, -2, true, asm:screw)");
    let (pred, args) = parse_fact(&printed, m.prefixes()).unwrap();
    assert_eq!(pred, Pred::name("p"));
    assert_eq!(&args, f);
    assert!(parse_fact("asm:p(1)", m.prefixes()).is_err());
    let e = parse_fact("zz:p(1, 2)", m.prefixes()).unwrap_err();
    assert_eq!(e.code(), "unknown-prefix");
}

#[test]
fn several_heads_and_redeclared_prefixes() {
    let m = run("@prefix asm: <http://other/> .\n a(1).\n b(?x), asm:c(?x, ?x) :- a(?x).");
    assert_eq!(m.count(&Pred::name("b")), 1);
    assert_eq!(m.count(&Pred::iri("http://other/c")), 1);
}

#[test]
fn chains_of_joins_with_complete_relations_are_probed_exactly() {
    // `q` and `r` are derived in components below `out`'s, so `out`'s joins with them
    // are probes of complete relations; the five-id bindings (wider than the old
    // inline rows) and the anonymous variable (e(1,2) and e(7,2) give one binding) must give
    // exactly the join, and a recursive rule that probes a complete relation must reach its fixpoint.
    let m = run(
        "e(1,2). e(7,2). e(2,3). e(3,4). e(4,6). e(6,1). e(1,5). w(2,7). w(3,8). w(5,9).\n\
                 q(?x,?y) :- e(?x,?y).\n\
                 r(?y,?z) :- w(?y,?z).\n\
                 out(?a,?b,?c,?d,?z) :- q(?a,?b), q(?b,?c), r(?b,?z), e(?c,?d), e(_,?a).\n\
                 reach(?a,?d) :- out(?a,_,_,?d,_).\n\
                 reach(?a,?d) :- reach(?a,?b), q(?b,?d).",
    );
    assert_eq!(
        ints(&m, "out"),
        vec![vec![1, 2, 3, 4, 7], vec![2, 3, 4, 6, 8]]
    );
    // from 4 and from 6 the cycle 1 2 3 4 6 (and 5 off 1) reaches every node
    let all: Vec<Vec<i64>> = [1, 2]
        .iter()
        .flat_map(|&a| (1..=6).map(move |d| vec![a, d]))
        .collect();
    assert_eq!(ints(&m, "reach"), all);
    // every derived fact has a proof whose premises are lower
    for f in m.facts(&Pred::name("out")) {
        let p = m.explain(&Pred::name("out"), &f).unwrap();
        let h = m.height(&p.pred, &p.args).unwrap();
        for q in &p.premises {
            assert!(m.height(&q.pred, &q.args).unwrap() < h);
        }
    }
}

/// Every fact of `m` as printed text, sorted, with its height and origin file.
fn dump(m: &Model) -> Vec<String> {
    let mut out = Vec::new();
    for p in m.predicates() {
        for f in m.facts(p) {
            let origin = m.origin(p, &f).map(|o| o.file.to_string());
            out.push(format!(
                "{} h={:?} o={origin:?}",
                format_fact(p, &f, m.prefixes()),
                m.height(p, &f)
            ));
        }
    }
    out.sort();
    out
}

const LADDER: &str = "rung(\"r1\", 1). rung(\"r2\", 2). rung(\"r3\", 2).\n\
    applies(\"r1\", \"k\"). applies(\"r2\", \"k\"). applies(\"r3\", \"k\"). applies(\"r3\", \"j\").\n\
    cand(?c, ?r, ?g) :- kind(?c, ?k), applies(?r, ?k), rung(?r, ?g), ~spent(?c, ?r).\n\
    beaten(?c, ?r) :- cand(?c, ?r, ?g), cand(?c, ?r2, ?g2), ?g2 < ?g.\n\
    chosen(?c, ?r) :- cand(?c, ?r, ?g), ~beaten(?c, ?r).\n\
    reach(?x, ?y) :- link(?x, ?y).\n\
    reach(?x, ?z) :- reach(?x, ?y), link(?y, ?z).";

/// The base: facts of `link` (a predicate with rules reads them too) and of `spent`.
fn ladder_base(db: &mut Database) {
    let o = db.add_origin(Origin {
        file: "base".into(),
        line: None,
    });
    for (a, b) in [(1, 2), (2, 3)] {
        db.add(&Pred::name("link"), &[Term::Int(a), Term::Int(b)], o);
    }
    db.add(
        &Pred::name("spent"),
        &[Term::string("c0"), Term::string("r1")],
        o,
    );
}

/// (predicate, arguments) of one evaluation's extra facts.
type Facts = Vec<(&'static str, Vec<Term>)>;

fn ladder_extras() -> Vec<Facts> {
    let c = |s: &str| Term::string(s);
    vec![
        vec![("kind", vec![c("c1"), c("k")])],
        vec![
            ("kind", vec![c("c2"), c("k")]),
            ("spent", vec![c("c2"), c("r1")]),
            // a duplicate of a base fact keeps the base's origin
            ("spent", vec![c("c0"), c("r1")]),
            ("link", vec![Term::Int(3), Term::Int(4)]),
            // a base fact of a predicate with rules
            ("reach", vec![Term::Int(4), Term::Int(9)]),
        ],
        vec![
            ("kind", vec![c("c3"), c("j")]),
            ("kind", vec![c("c3"), c("k")]),
            ("kind", vec![c("c3"), c("k")]),
            ("link", vec![Term::Int(2), Term::Int(3)]),
        ],
        vec![],
    ]
}

#[test]
fn a_prepared_program_gives_the_model_of_a_whole_evaluation_each_time() {
    let prog = program(LADDER);
    let mut base = Database::new();
    ladder_base(&mut base);
    let prepared = Prepared::new(&prog, base, &[]).unwrap();
    // twice over: the second round runs on the plans the first one cached
    for round in 0..2 {
        for facts in ladder_extras() {
            let mut whole = Database::new();
            ladder_base(&mut whole);
            let ow = whole.add_origin(Origin {
                file: "extra".into(),
                line: None,
            });
            let mut extra = prepared.with();
            let oe = extra.add_origin(Origin {
                file: "extra".into(),
                line: None,
            });
            for (p, args) in &facts {
                whole.add(&Pred::name(p), args, ow);
                extra.add(&Pred::name(p), args, oe);
            }
            let expected = evaluate(&prog, whole, &Limits::default()).unwrap();
            let got = extra.evaluate(&Limits::default()).unwrap();
            assert_eq!(
                dump(&got),
                dump(&expected),
                "round {round}, extra {facts:?}"
            );
            assert_eq!(got.stats().base_facts, expected.stats().base_facts);
            assert_eq!(got.stats().derived_facts, expected.stats().derived_facts);
        }
    }
    // the extra facts of one evaluation do not stay for the next
    let m = prepared.with().evaluate(&Limits::default()).unwrap();
    assert!(m.facts(&Pred::name("chosen")).is_empty());
    assert_eq!(m.facts(&Pred::name("reach")).len(), 3);
    // and a proof of a prepared model names the rule and the extra fact
    let mut extra = prepared.with();
    let o = extra.add_origin(Origin {
        file: "observation".into(),
        line: None,
    });
    extra.add(
        &Pred::name("kind"),
        &[Term::string("c9"), Term::string("k")],
        o,
    );
    let m = extra.evaluate(&Limits::default()).unwrap();
    let proof = m
        .explain(
            &Pred::name("chosen"),
            &[Term::string("c9"), Term::string("r1")],
        )
        .expect("chosen(c9, r1) is derived");
    let text = proof.to_json().to_string();
    assert!(text.contains("observation"), "{text}");
    assert!(text.contains("t.dl"), "{text}");
}

#[test]
fn a_prepared_program_rejects_facts_it_cannot_hold() {
    let prog = program(LADDER);
    let more = [(Pred::name("note"), 1)];
    let prepared = Prepared::new(&prog, Database::new(), &more).unwrap();
    // one evaluation with the fact `pred(args)`, from the file `extra`
    let with = |pred: &str, args: &[Term]| {
        let mut extra = prepared.with();
        let o = extra.add_origin(Origin {
            file: "extra".into(),
            line: None,
        });
        extra.add(&Pred::name(pred), args, o);
        extra.evaluate(&Limits::default())
    };
    // an undeclared predicate, and a known one with another arity
    for (pred, code) in [("nowhere", "unknown-predicate"), ("kind", "arity-mismatch")] {
        let e = with(pred, &[Term::Int(1)]).err().expect("an error");
        assert_eq!(e.code(), code);
        assert!(e.to_string().contains(pred), "{e}");
    }
    // a declared predicate is a table of the model, its fact with its origin
    let m = with("note", &[Term::Int(7)]).unwrap();
    let note = Pred::name("note");
    assert!(m.contains(&note, &[Term::Int(7)]));
    assert_eq!(&*m.origin(&note, &[Term::Int(7)]).unwrap().file, "extra");
    // declaring a predicate of the rules with another arity is an error at once
    let bad = [(Pred::name("kind"), 3)];
    let e = Prepared::new(&prog, Database::new(), &bad)
        .err()
        .expect("an error");
    assert_eq!(e.code(), "arity-mismatch");
}
