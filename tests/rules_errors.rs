//! Every class of rule error, from a fixture in `tests/fixtures/rules/`: the diagnostic
//! code and the exact line:column.

use asmkb::diag::Diagnostic;
use asmkb::rules::{Program, RuleError, Source};

fn errors_of(name: &str) -> Vec<RuleError> {
    let path = format!("{}/tests/fixtures/rules/{name}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap();
    match Program::parse(&[Source::new(format!("tests/fixtures/rules/{name}"), text)]) {
        Ok(_) => panic!("{name} parsed without errors"),
        Err(e) => e,
    }
}

/// (code, line, column) of each error.
fn summary(errors: &[RuleError]) -> Vec<(&'static str, usize, usize)> {
    errors
        .iter()
        .map(|e| (e.code(), e.location().line, e.location().column))
        .collect()
}

fn single(name: &str, code: &str, line: usize, column: usize) -> Diagnostic {
    let errors = errors_of(name);
    assert_eq!(summary(&errors), vec![(code, line, column)], "{errors:#?}");
    let d = Diagnostic::from(&errors[0]);
    assert_eq!(d.code, code);
    let loc = d.location.clone().unwrap();
    assert_eq!(&*loc.file, format!("tests/fixtures/rules/{name}"));
    assert_eq!((loc.line, loc.column), (line, column));
    assert!(d.hint.as_deref().is_some_and(|h| !h.is_empty()));
    d
}

#[test]
fn syntax_error() {
    let d = single("syntax.dl", "rule-syntax", 2, 30);
    assert_eq!(d.message, "expected `,` or `.`, found `edge`");
    assert_eq!(
        d.to_string().lines().next().unwrap(),
        "tests/fixtures/rules/syntax.dl:2:30: error[rule-syntax]: expected `,` or `.`, found `edge`"
    );
}

#[test]
fn unknown_prefix() {
    let d = single("unknown_prefix.dl", "unknown-prefix", 3, 14);
    assert_eq!(d.message, "unknown prefix `ex:`");
    assert!(d.hint.unwrap().contains("@prefix ex:"));
}

#[test]
fn unsafe_variables() {
    let d = single("unsafe_head.dl", "unsafe-variable", 2, 12);
    assert!(d.message.contains("`?z` in the head"), "{}", d.message);
    let d = single("unsafe_negation.dl", "unsafe-variable", 3, 34);
    assert!(
        d.message.contains("`?t` in a negated atom"),
        "{}",
        d.message
    );
    let d = single("unsafe_comparison.dl", "unsafe-variable", 2, 22);
    assert!(d.message.contains("`?g` in a comparison"), "{}", d.message);
}

#[test]
fn arity_clash_names_both_places() {
    let d = single("arity_clash.dl", "arity-clash", 4, 13);
    assert!(
        d.message.contains("`edge` is used with 3 argument(s) here"),
        "{}",
        d.message
    );
    assert!(
        d.message
            .contains("with 2 at tests/fixtures/rules/arity_clash.dl:1:1"),
        "{}",
        d.message
    );
}

#[test]
fn arity_clash_across_files() {
    let e = Program::parse(&[
        Source::new("a.dl", "p(?x) :- q(?x) ."),
        Source::new("b.dl", "r(?x) :- q(?x, ?x) ."),
    ])
    .unwrap_err();
    assert_eq!(summary(&e), vec![("arity-clash", 1, 10)]);
    assert_eq!(&*e[0].location().file, "b.dl");
    assert!(e[0].to_string().contains("a.dl:1:10"), "{}", e[0]);
}

#[test]
fn iri_predicate_with_wrong_arity() {
    let d = single("iri_arity.dl", "iri-arity", 2, 14);
    assert!(
        d.message.contains("`rdf:type` has 1 argument(s)"),
        "{}",
        d.message
    );
}

#[test]
fn negation_through_recursion_names_the_cycle() {
    let d = single("unstratifiable.dl", "unstratifiable", 1, 21);
    assert_eq!(d.message, "negation through recursion: p -> ~q -> r -> p");
}

#[test]
fn nesting_too_deep() {
    let d = single("too_deep.dl", "nesting-too-deep", 2, 90);
    assert!(d.message.contains("deeper than 64"), "{}", d.message);
    // 100,000 nested parentheses: an error, not a stack overflow.
    let n = 100_000;
    let text = format!(
        "val(?y) :- num(?x), ?y = {}?x{} .\nok(1) .\nbad(",
        "(".repeat(n),
        ")".repeat(n)
    );
    let e = Program::parse(&[Source::new("deep.dl", text)]).unwrap_err();
    assert_eq!(
        summary(&e),
        vec![("nesting-too-deep", 1, 90), ("rule-syntax", 3, 5)]
    );
}

#[test]
fn all_errors_of_a_file_are_reported() {
    let e = errors_of("many.dl");
    assert_eq!(
        summary(&e),
        vec![
            ("rule-syntax", 2, 16),
            ("unsafe-variable", 3, 3),
            ("unknown-prefix", 4, 10),
            ("arity-clash", 5, 10),
        ],
        "{e:#?}"
    );
}

#[test]
fn lexical_errors() {
    let e = Program::parse(&[Source::new(
        "lex.dl",
        "p(\"abc) .\nq(1) :- r(1), $ .\ns(99999999999999999999) .",
    )])
    .unwrap_err();
    let s = summary(&e);
    assert_eq!(s[0], ("rule-syntax", 1, 3));
    assert!(s.contains(&("rule-syntax", 2, 15)), "{e:#?}");
    assert!(s.contains(&("rule-syntax", 3, 3)), "{e:#?}");
}
