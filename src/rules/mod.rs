//! A Datalog rule engine with stratified negation, arithmetic and proof trees, on
//! [datafrog](https://docs.rs/datafrog).
//!
//! The engine knows nothing about RDF stores: the KB layer puts the store's triples
//! (and any other facts) into a [`Database`], [`evaluate`]s a [`Program`] over it and
//! writes [`Model::derived_triples`] back.
//!
//! # Language (`rules/*.dl`)
//!
//! ```text
//! @prefix m: <https://w3id.org/asmkb/mission/paper-example#> .   % comment to end of line
//! [dowel-insertion]
//! asm:applicableSkill(?a, asm:insert) :- asm:attachmentType(?a, asm:cylindricalInsertion),
//!     asm:movingPart(?a, ?p), rdf:type(?p, asm:Dowel) .
//! fits(?peg, ?hole) :- dia(?peg, ?d), bore(?hole, ?b), ?gap = ?b - ?d, ?gap >= 0.0,
//!     ?gap <= 0.1, ~blocked(?hole, _) .
//! edge(1, 2) .                                                    % a fact
//! ```
//!
//! - An atom whose predicate is an IRI (`asm:hasFeature`, `<http://...>`) is a triple:
//!   arity 2. A lowercase name (`[a-z_][A-Za-z0-9_-]*`) is an internal relation of any
//!   fixed arity.
//! - Constants: IRIs, `"strings"` (escapes `\n \t \r \" \' \\ \uXXXX`, optionally
//!   `^^datatype` or `@lang`), integers, decimals (`6.0`, `-0.5`, `1e3`), `true`,
//!   `false`, blank nodes `_:b`. Variables `?x`; `_` or `?_` is anonymous.
//! - Body literals: atoms, negated atoms `~atom` (stratified), comparisons
//!   `< <= = != >= >` between expressions over `+ - * /` and `abs(e)`, and assignments
//!   `?v = expr` binding a variable not bound otherwise. Numbers compare numerically
//!   across integers and decimals; other terms compare equal when identical and
//!   strings are ordered.
//! - `[name]` before a rule names it; otherwise its name is `file:line`. Several head
//!   atoms (`p(?x), q(?x) :- ...`) make one rule per head.
//! - `rdf: rdfs: owl: xsd: asm: kb:` are predeclared; `@prefix` may redeclare them.
//!
//! All errors of a program are reported at once ([`RuleError`], converting into
//! [`crate::diag::Diagnostic`]).
//!
//! # Evaluation and proofs
//!
//! See [`eval`](self) for the plan and datafrog evaluation, and [`Model::explain`]
//! for proofs. [`Limits`] bounds the number of facts and the time.
//!
//! # Internals
//!
//! the Datalog engine on datafrog: `syntax` (lexer and parser with error recovery),
//! `check` (safety, arities, stratification with the cycle named), `eval` (interned
//! terms, join planning, semi-naive evaluation with datafrog `Iteration`s, limits on
//! facts and time, heights per fact), `proof` (minimal-height proof trees, text and
//! JSON), `whynot` (why a fact does not hold: per rule whose head unifies, the first
//! failing premise in body order with its bindings, recursively to a depth), `view` (a
//! model's binary facts by term id, `Pairs` and `TermId`, for callers that read many
//! facts: no term cloned). It knows nothing of oxigraph: a `Database` in, a `Model`
//! out. `evaluate` is `compile` (checks, predicate numbering, compiled rules, the
//! sorted tables of the predicates without rules) then `run` (the strata); a `Prepared`
//! keeps the first half, and the stratum plans of its first run, for a caller that
//! evaluates one program over one base many times with a few more facts each
//! (`Prepared::with` -> `Extra::add` -> `Extra::evaluate`: the extra facts merge into
//! copies of the sorted base tables; the model is the one `evaluate` gives on base plus
//! extra, which a unit test checks fact by fact with heights and origins). See
//! docs/RULES.md. Evaluation runs one strongly connected component of the predicate
//! graph at a time, dependencies first (`Rule::component`; the strata, which count
//! negation only, are what `infer` reports): a rule's atoms of lower components are
//! complete, and a join of bindings with such a complete relation is a probe
//! (`Out::Probe`: binary search in the sorted static index, then the next stage on each
//! match) instead of a datafrog variable of bindings merged and sorted each round; only
//! joins inside a recursive component are semi-naive joins of variables. Rows of up to
//! five ids are inline (`term::Row`, 24 bytes), which covers the bindings of the
//! shipped three-atom rules.

mod check;
mod error;
mod eval;
mod proof;
mod syntax;
mod term;
mod view;
mod whynot;

pub use error::{EvalError, RuleError};
pub use eval::{Database, EvalStats, Extra, LineResolver, Model, OriginId, Prepared, evaluate};
pub use proof::{MAX_PROOF_DEPTH, Proof};
pub use syntax::MAX_EXPR_DEPTH;
pub use term::{
    ASM, BinOp, CmpOp, Decimal, KB, Num, OWL, Pred, PredDisplay, Prefixes, RDF, RDFS, Term,
    TermDisplay, XSD, format_fact,
};
pub use view::{Pairs, TermId};
pub use whynot::{Attempt, FailedPremise, WHY_NOT_STEPS, WhyNot};

use std::sync::Arc;
use std::time::Duration;

/// A rule file's text and the name to show in messages (its path as the user gave it).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Source {
    pub name: String,
    pub text: String,
}

impl Source {
    pub fn new(name: impl Into<String>, text: impl Into<String>) -> Self {
        Source {
            name: name.into(),
            text: text.into(),
        }
    }
}

/// Where a base fact comes from.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Origin {
    pub file: String,
    pub line: Option<usize>,
}

/// The rule that derived a fact in a [`Proof`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RuleRef {
    pub name: String,
    pub file: String,
    pub line: usize,
}

/// Bounds of one evaluation.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Limits {
    /// Maximum number of facts (base and derived, and also the bindings one round of a
    /// rule may produce). Raised by `--max-facts`.
    pub max_facts: usize,
    /// Raised by `--timeout`.
    pub timeout: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_facts: 50_000_000,
            timeout: Duration::from_secs(60),
        }
    }
}

/// A checked, stratified rule program.
#[derive(Debug, Clone)]
pub struct Program {
    checked: Arc<check::Checked>,
    prefixes: Prefixes,
}

impl Program {
    /// Parses and checks all sources together (arities and strata are global). Returns
    /// every error found, sorted by location.
    pub fn parse(sources: &[Source]) -> Result<Program, Vec<RuleError>> {
        let mut errors = Vec::new();
        let mut files = Vec::new();
        let mut prefixes = Prefixes::new();
        for s in sources {
            let parsed = syntax::parse_file(&s.name, &s.text, &mut errors);
            for (p, ns) in parsed.prefixes.iter() {
                prefixes.insert(p, ns);
            }
            files.push((s.name.clone(), parsed.rules));
        }
        let checked = check::check(&files, &prefixes, &mut errors);
        if !errors.is_empty() {
            errors.sort_by(|a, b| a.location().cmp(b.location()));
            return Err(errors);
        }
        Ok(Program {
            checked: Arc::new(checked),
            prefixes,
        })
    }

    /// The predeclared prefixes and those declared in the files (a later file's
    /// declaration of the same prefix wins).
    pub fn prefixes(&self) -> &Prefixes {
        &self.prefixes
    }

    /// Number of rules (a rule with several heads counts once per head).
    pub fn rule_count(&self) -> usize {
        self.checked.rules.len()
    }

    /// Number of facts stated in the rule files.
    pub fn fact_count(&self) -> usize {
        self.checked.facts.len()
    }

    /// Number of strata.
    pub fn strata(&self) -> usize {
        self.checked.n_strata
    }

    /// Predicates of rule bodies that no rule and no fact of the program defines, each
    /// with where it is first written (file order), sorted by that location. Whether
    /// the data gives them facts is the caller's question.
    pub fn undefined_body_predicates(&self) -> Vec<(Pred, crate::diag::Location)> {
        let c = &self.checked;
        let defined: std::collections::HashSet<&Pred> = c
            .rules
            .iter()
            .map(|r| &r.head.pred)
            .chain(c.facts.iter().map(|f| &f.pred))
            .collect();
        let mut seen = std::collections::HashSet::new();
        let mut out: Vec<(Pred, crate::diag::Location)> = c
            .body_atoms
            .iter()
            .filter(|(p, _)| !defined.contains(p) && seen.insert(p.clone()))
            .cloned()
            .collect();
        out.sort_by(|a, b| a.1.cmp(&b.1));
        out
    }

    /// Predicates that rules derive (heads) or facts of the rule files state.
    pub fn defined_predicates(&self) -> Vec<Pred> {
        let c = &self.checked;
        let mut v: Vec<Pred> = c
            .rules
            .iter()
            .map(|r| r.head.pred.clone())
            .chain(c.facts.iter().map(|f| f.pred.clone()))
            .collect();
        v.sort();
        v.dedup();
        v
    }

    /// Predicates used by the program with their arities, sorted.
    pub fn predicates(&self) -> Vec<(Pred, usize)> {
        let mut v: Vec<_> = self
            .checked
            .arities
            .iter()
            .map(|(p, a)| (p.clone(), *a))
            .collect();
        v.sort();
        v
    }
}

/// Parses one ground fact such as
/// `asm:applicableSkill(<https://w3id.org/asmkb/mission/paper-example#a1>, asm:screw)`
/// (a trailing `.` is allowed). Errors are located in the pseudo-file `<fact>`.
pub fn parse_fact(text: &str, prefixes: &Prefixes) -> Result<(Pred, Vec<Term>), RuleError> {
    let (pred, args) = syntax::parse_ground_atom("<fact>", text, prefixes)?;
    if matches!(pred, Pred::Iri(_)) && args.len() != 2 {
        return Err(RuleError::IriArity {
            loc: crate::diag::Location::new("<fact>", 1, 1),
            pred: pred.display(prefixes).to_string(),
            arity: args.len(),
        });
    }
    Ok((pred, args))
}

#[cfg(test)]
mod tests;
