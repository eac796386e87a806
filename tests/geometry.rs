//! Geometry grounding: shapes, placements, inferred features, fit classes, derived
//! blocked-by relations and their comparison with the declared ones.

use std::path::{Path, PathBuf};

use asmkb::diag::Diagnostic;
use asmkb::kb::geometry::{self, Grounding};
use asmkb::kb::reason::{RuleSources, load_rules};
use asmkb::kb::{KbSources, KnowledgeBase};
use asmkb::rules::{Limits, Model, Pred, Term};
use asmkb::vocab;
use asmkb::workspace::{MissionSource, read_mission};

fn home() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn fixture(name: &str) -> PathBuf {
    home().join("tests/fixtures/geometry").join(name)
}

struct Run {
    kb: KnowledgeBase,
    model: Model,
    grounding: Grounding,
    warnings: Vec<Diagnostic>,
}

/// Loads the shipped KB, `extra` Turtle and the mission, grounds geometry, reasons, and
/// merges the derived blocks (reasoning again with them as facts).
fn run(extra: &[PathBuf], mission: &Path) -> Run {
    let mut src = KbSources::new(home());
    src.extra = extra.to_vec();
    let (mut kb, _) = KnowledgeBase::load(&src).unwrap_or_else(|e| panic!("load: {e:?}"));
    let m = read_mission(MissionSource::File(mission), 1 << 20)
        .unwrap_or_else(|e| panic!("mission: {e:?}"));
    kb.add_mission(&m)
        .unwrap_or_else(|e| panic!("add mission: {e:?}"));
    let program = load_rules(&RuleSources {
        home: home(),
        shipped: true,
        extra: vec![],
        max_file_size: 1 << 26,
    })
    .unwrap_or_else(|e| panic!("rules: {e:?}"));
    let limits = Limits::default();
    geometry::ground(&mut kb).unwrap();
    let model = kb.materialize(&program, &limits).unwrap();
    let (model, grounding, warnings) =
        geometry::merge_blocks(&mut kb, &program, &limits, model).unwrap();
    Run {
        kb,
        model,
        grounding,
        warnings,
    }
}

fn pairs(g: &Grounding) -> Vec<(String, String)> {
    g.blocks
        .iter()
        .map(|b| (b.attachment.clone(), b.part.clone()))
        .collect()
}

fn p(a: &str, b: &str) -> (String, String) {
    (a.to_string(), b.to_string())
}

#[test]
fn geometry_paper_example_placed_in_its_file_derives_listing_1() {
    let r = run(&[], &home().join("examples/paper-example.yaml"));
    assert!(
        r.grounding.ungrounded.is_empty(),
        "{:?}",
        r.grounding.ungrounded
    );
    assert_eq!(pairs(&r.grounding), vec![p("a1", "pA"), p("a2", "pA")]);
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    // the origin names the shapes' lines in kb/shapes.ttl and the placements' in the mission
    let text = std::fs::read_to_string(home().join("examples/paper-example.yaml")).unwrap();
    let line_of = |needle: &str| text.lines().position(|l| l.contains(needle)).unwrap() + 1;
    let shapes = std::fs::read_to_string(home().join("kb/shapes.ttl")).unwrap();
    let shape_line = |needle: &str| shapes.lines().position(|l| l.starts_with(needle)).unwrap() + 1;
    let b = &r.grounding.blocks[0];
    assert_eq!((b.moving.as_str(), b.direction.as_str()), ("pB", "-z"));
    let file = home()
        .join("examples/paper-example.yaml")
        .display()
        .to_string();
    let want = format!(
        "geometry: cast of pB (kb:screw0: cylinder radius 1.5 height 10 at kb/shapes.ttl:{}; placed at {file}:{}:7) along -z into its placement hits pA (kb:plain-tile: cuboid 50 x 50 x 5 at kb/shapes.ttl:{}; placed at {file}:{}:7)",
        shape_line("kb:screw0 asm:shape"),
        line_of("pB: {x: 25"),
        shape_line("kb:plain-tile asm:shape"),
        line_of("pA: {x: 0")
    );
    assert_eq!(b.computation, want);
    // the merged model has the derived must-precede links, located at the declared lines
    let problem = r.kb.plan_problem(&r.model).unwrap();
    assert_eq!(problem.must_precede.len(), 2);
    for pr in &problem.must_precede {
        assert_eq!(&*pr.loc.file, file);
        assert_eq!(
            pr.loc.line,
            line_of(&format!("{}: pA", problem.attachments[pr.before].id))
        );
    }
}

#[test]
fn geometry_paper_example_derives_listing_1() {
    // placements given in Turtle (the KB), the mission without them
    let r = run(
        &[fixture("paper-example-placements.ttl")],
        &fixture("listing-1.yaml"),
    );
    assert!(
        r.grounding.ungrounded.is_empty(),
        "{:?}",
        r.grounding.ungrounded
    );
    assert_eq!(pairs(&r.grounding), vec![p("a1", "pA"), p("a2", "pA")]);
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    // the derived facts are in the model, with the cast as their origin
    let ns = vocab::mission_ns("paper-example");
    let args = [Term::iri(&format!("{ns}a1")), Term::iri(&format!("{ns}pA"))];
    let pred = Pred::iri(&vocab::asm("derivedBlockedBy"));
    assert!(r.model.contains(&pred, &args));
    let origin = r.model.origin(&pred, &args).expect("an origin");
    let placed = std::fs::read_to_string(fixture("paper-example-placements.ttl")).unwrap();
    let pa_line = placed.lines().position(|l| l.starts_with("m:pA")).unwrap() + 1;
    assert!(
        origin
            .file
            .starts_with("geometry: cast of pB (kb:screw0: cylinder radius 1.5 height 10 at kb/shapes.ttl:")
            && origin.file.contains(" along -z ")
            && origin.file.contains(&format!(
                "hits pA (kb:plain-tile: cuboid 50 x 50 x 5 at kb/shapes.ttl:21; placed at {}:{pa_line}:",
                fixture("paper-example-placements.ttl").display()
            )),
        "{origin:?}"
    );
    // pi-hat: once A is glued on, the screw from below (the rules' alternative) is free
    let below: Vec<_> = r
        .grounding
        .casts
        .iter()
        .filter(|c| !c.effective && c.moving == "pB")
        .collect();
    assert_eq!(below.len(), 2, "{:?}", r.grounding.casts);
    for c in below {
        assert_eq!(c.direction, "+z");
        assert!(c.blockers.is_empty(), "{c:?}");
        assert!(c.mates.contains(&"pC".to_string()) || c.mates.contains(&"pD".to_string()));
    }
    // A itself comes down onto the screw's top face: touching, not blocked
    let a0 = r
        .grounding
        .casts
        .iter()
        .find(|c| c.attachment == "a0")
        .unwrap();
    assert!(a0.blockers.is_empty(), "{a0:?}");
}

#[test]
fn geometry_unknown_cylinder_gets_insertion() {
    let r = run(&[fixture("rod.ttl")], &fixture("rod.yaml"));
    assert_eq!(
        r.grounding.features.len(),
        0,
        "features come from ground(), not the casts"
    );
    let ns = vocab::mission_ns("rod-insertion");
    let a = |id: &str| Term::iri(&format!("{ns}{id}"));
    // the rod type has a cylindrical body of diameter 6, length 30
    let body = Term::iri(&format!("{}rod-shape-0", geometry::GEOMETRY_NS));
    assert!(r.model.contains(
        &Pred::iri(vocab::RDF_TYPE),
        &[body.clone(), Term::iri(&vocab::asm("CylindricalBody"))]
    ));
    let d = r.model.facts(&Pred::iri(&vocab::asm("diameter")));
    assert!(
        d.iter()
            .any(|row| row[0] == body && row[1].as_num().map(|n| n.as_f64()) == Some(6.0))
    );
    let origin = r
        .model
        .origin(
            &Pred::iri(&vocab::asm("diameter")),
            &[
                body.clone(),
                d.iter().find(|row| row[0] == body).unwrap()[1].clone(),
            ],
        )
        .unwrap();
    assert!(
        origin.file.contains("cylinder radius 3 height 30"),
        "{origin:?}"
    );
    let ty = Pred::iri(&vocab::asm("attachmentType"));
    let insertion = Term::iri(&vocab::asm("cylindricalInsertion"));
    assert!(r.model.contains(&ty, &[a("into61"), insertion.clone()]));
    assert!(!r.model.contains(&ty, &[a("into59"), insertion]));
    // fit classes and feasibility from rules/geometry.dl
    let fit = Pred::iri(&vocab::asm("fitClass"));
    assert!(
        r.model
            .contains(&fit, &[a("into61"), Term::iri(&vocab::asm("clearanceFit"))])
    );
    assert!(r.model.contains(
        &fit,
        &[a("into59"), Term::iri(&vocab::asm("interferenceFit"))]
    ));
    let feasible = Pred::iri(&vocab::asm("insertionFeasible"));
    assert!(
        r.model
            .contains(&feasible, &[a("into61"), Term::Bool(true)])
    );
    assert!(
        r.model
            .contains(&feasible, &[a("into59"), Term::Bool(false)])
    );
    assert!(
        !r.model
            .contains(&feasible, &[a("into59"), Term::Bool(true)])
    );
}

#[test]
fn geometry_wrs_belt_drive_spacer_blocked_by_pulley() {
    let r = run(&[], &home().join("examples/wrs2020-belt-drive.yaml"));
    let got = pairs(&r.grounding);
    assert!(
        got.contains(&p("spacer_on_shaft", "output_pulley")),
        "{got:?}"
    );
    // the housing's way in from the front crosses the spacer's, the pulley's and its clamp
    // screws' places (implied by the declared order); the pulley covers the motor's screws
    // (declared)
    let mut want = vec![
        p("bearing_in_plate", "bearing_spacer"),
        p("bearing_in_plate", "output_pulley"),
        p("bearing_in_plate", "screw_op1"),
        p("bearing_in_plate", "screw_op2"),
    ];
    for i in 1..=6 {
        want.push(p(&format!("motor_screw{i}"), "motor_pulley"));
    }
    want.push(p("spacer_on_shaft", "output_pulley"));
    assert_eq!(got, want);
    // the pulley itself goes on freely, onto the spacer's face
    assert!(
        !got.iter().any(|(a, _)| a == "output_pulley_on_shaft"),
        "{got:?}"
    );
    // derived and declared agree: the declared relations geometry judges are derived, the
    // others are implied by the declared order; the shaft's relations to the end cap and
    // spacer (parts joined to the shaft) are not judged by a cast of the shaft alone
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    let shaft = r
        .grounding
        .casts
        .iter()
        .find(|c| c.effective && c.attachment == "shaft_in_bearing")
        .unwrap();
    assert!(shaft.blockers.is_empty(), "{shaft:?}");
    assert!(
        shaft.mates.contains(&"bearing_spacer".to_string()),
        "{shaft:?}"
    );
    // the grounded parts are the placed ones
    for part in ["screw_bh1", "screw_ec", "idler_pin", "belt", "base"] {
        assert!(
            r.grounding.ungrounded.iter().any(|u| u == part),
            "{part}: {:?}",
            r.grounding.ungrounded
        );
    }
    assert_eq!(r.grounding.ungrounded.len(), 34 - 16);
    assert!(r.kb.mission().is_some());
}

#[test]
fn geometry_unconfirmed_declared_relation_names_both_places() {
    // the WRS example with its end cap screw placed: `end_cap_screw` blocked-by
    // `bearing_spacer` is declared for a procedural reason geometry does not see
    let text = std::fs::read_to_string(home().join("examples/wrs2020-belt-drive.yaml")).unwrap()
        + "  screw_ec: {x: 0, y: 35, z: 60, qx: -0.7071068, qw: 0.7071068}\n";
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("wrs.yaml");
    std::fs::write(&path, &text).unwrap();
    let r = run(&[], &path);
    let codes: Vec<(&str, &str)> = r
        .warnings
        .iter()
        .map(|d| (d.code, d.message.as_str()))
        .collect();
    assert_eq!(r.warnings.len(), 1, "{codes:?}");
    let d = &r.warnings[0];
    assert_eq!(d.code, "geometry-blocked-by-unconfirmed");
    let shown = path.display().to_string();
    let line = text
        .lines()
        .position(|l| l.contains("end_cap_screw: bearing_spacer"))
        .unwrap()
        + 1;
    assert!(
        d.message.starts_with(&format!(
            "`end_cap_screw` blocked-by `bearing_spacer` is declared at {shown}:{line}:"
        )),
        "{}",
        d.message
    );
    assert!(
        d.message
            .contains("bearing_spacer is clear of the swept shape"),
        "{}",
        d.message
    );
    assert!(
        d.message.contains(
            "geometry: cast of screw_ec (kb:screw-m4: cylinder radius 2 height 10 at kb/shapes.ttl:"
        ),
        "{}",
        d.message
    );
    assert_eq!(d.location.as_ref().unwrap().line, line);
}

#[test]
fn geometry_bad_shapes_are_located() {
    let mut src = KbSources::new(home());
    src.extra = vec![fixture("bad-shapes.ttl")];
    let (kb, _) = KnowledgeBase::load(&src).unwrap_or_else(|e| panic!("load: {e:?}"));
    let diags = geometry::check_shapes(&kb);
    let shown = fixture("bad-shapes.ttl").display().to_string();
    let at = |needle: &str| -> usize {
        std::fs::read_to_string(fixture("bad-shapes.ttl"))
            .unwrap()
            .lines()
            .position(|l| l.contains(needle))
            .unwrap()
            + 1
    };
    assert_eq!(diags.len(), 2, "{diags:?}");
    let neg = diags
        .iter()
        .find(|d| d.message.contains("negative-rod"))
        .unwrap();
    assert!(
        neg.message
            .contains("radius of the cylinder must be a positive number"),
        "{}",
        neg.message
    );
    let loc = neg.location.as_ref().unwrap();
    assert_eq!(
        (&*loc.file, loc.line),
        (shown.as_str(), at("asm:radius -1.5"))
    );
    let missing = diags
        .iter()
        .find(|d| d.message.contains("flat-box"))
        .unwrap();
    assert!(
        missing.message.contains("the cuboid has no asm:height"),
        "{}",
        missing.message
    );
    let loc = missing.location.as_ref().unwrap();
    assert_eq!(
        (&*loc.file, loc.line),
        (shown.as_str(), at("asm:width 10.0"))
    );
    // the shipped shapes are all fine
    let (kb, _) = KnowledgeBase::load(&KbSources::new(home())).unwrap();
    assert!(geometry::check_shapes(&kb).is_empty());
    assert!(kb.shapes().len() >= 23);
}
