//! Errors of the rule language ([`RuleError`], found by [`Program::parse`](super::Program::parse)
//! and [`parse_fact`](super::parse_fact)) and of evaluation ([`EvalError`]).

use crate::diag::{Diagnostic, Location};
use std::time::Duration;

/// A problem in a rule file. Every variant carries the location it is about.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RuleError {
    #[error("{loc}: {message}")]
    Syntax {
        loc: Location,
        message: String,
        hint: String,
    },
    #[error("{loc}: unknown prefix `{prefix}:`")]
    UnknownPrefix { loc: Location, prefix: String },
    #[error("{loc}: variable `{var}` {context} is not bound by a positive atom of the body")]
    UnsafeVariable {
        loc: Location,
        var: String,
        /// Where the variable occurs: "in the head", "in a negated atom", "in a comparison".
        context: &'static str,
    },
    #[error(
        "{loc}: `{pred}` is used with {arity} argument(s) here but with {first_arity} at {first}"
    )]
    ArityClash {
        loc: Location,
        pred: String,
        arity: usize,
        first: Location,
        first_arity: usize,
    },
    #[error(
        "{loc}: the IRI predicate `{pred}` has {arity} argument(s); IRI predicates are triples and take exactly 2"
    )]
    IriArity {
        loc: Location,
        pred: String,
        arity: usize,
    },
    #[error("{loc}: negation through recursion: {cycle}")]
    Unstratifiable { loc: Location, cycle: String },
    #[error("{loc}: expression nested deeper than {limit} levels")]
    TooDeep { loc: Location, limit: usize },
}

impl RuleError {
    pub fn location(&self) -> &Location {
        match self {
            RuleError::Syntax { loc, .. }
            | RuleError::UnknownPrefix { loc, .. }
            | RuleError::UnsafeVariable { loc, .. }
            | RuleError::ArityClash { loc, .. }
            | RuleError::IriArity { loc, .. }
            | RuleError::Unstratifiable { loc, .. }
            | RuleError::TooDeep { loc, .. } => loc,
        }
    }

    /// The stable diagnostic code.
    pub fn code(&self) -> &'static str {
        match self {
            RuleError::Syntax { .. } => "rule-syntax",
            RuleError::UnknownPrefix { .. } => "unknown-prefix",
            RuleError::UnsafeVariable { .. } => "unsafe-variable",
            RuleError::ArityClash { .. } => "arity-clash",
            RuleError::IriArity { .. } => "iri-arity",
            RuleError::Unstratifiable { .. } => "unstratifiable",
            RuleError::TooDeep { .. } => "nesting-too-deep",
        }
    }

    /// The message without the location.
    pub fn message(&self) -> String {
        let full = self.to_string();
        let prefix = format!("{}: ", self.location());
        full.strip_prefix(&prefix).unwrap_or(&full).to_string()
    }

    pub fn hint(&self) -> String {
        match self {
            RuleError::Syntax { hint, .. } => hint.clone(),
            RuleError::UnknownPrefix { prefix, .. } => format!(
                "declare it with `@prefix {prefix}: <...> .` before its first use; \
                 rdf: rdfs: owl: xsd: asm: kb: are predeclared"
            ),
            RuleError::UnsafeVariable { var, .. } => format!(
                "add a positive atom that binds `{var}`, or bind it with an assignment \
                 `{var} = <expression>` over bound variables"
            ),
            RuleError::ArityClash { pred, .. } => format!(
                "a relation has one arity throughout all rule files: rename one of the \
                 `{pred}` relations or fix its arguments"
            ),
            RuleError::IriArity { .. } => {
                "write `pred(?subject, ?object)`, or use a lowercase internal relation \
                 name for other arities"
                    .to_string()
            }
            RuleError::Unstratifiable { .. } => {
                "a relation must not depend on its own negation: compute the negated \
                 relation from facts that do not depend on the rule's head"
                    .to_string()
            }
            RuleError::TooDeep { .. } => {
                "split the expression with intermediate assignments `?t = ...`".to_string()
            }
        }
    }
}

impl From<&RuleError> for Diagnostic {
    fn from(e: &RuleError) -> Self {
        Diagnostic::error(e.code(), e.message())
            .at(e.location().clone())
            .hint(e.hint())
    }
}

/// Evaluation stopped before the fixpoint.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EvalError {
    #[error(
        "evaluation stopped: {count} facts reached the limit of {limit} (relation `{pred}` was growing)"
    )]
    TooManyFacts {
        pred: String,
        count: usize,
        limit: usize,
    },
    #[error(
        "evaluation stopped after {elapsed:?}, the time limit is {limit:?} (relation `{pred}` was growing, {count} facts so far)"
    )]
    Timeout {
        pred: String,
        count: usize,
        elapsed: Duration,
        limit: Duration,
    },
    #[error("`{pred}` has {arity} argument(s) in the data but {expected} in the rules")]
    ArityMismatch {
        pred: String,
        arity: usize,
        expected: usize,
    },
    #[error(
        "`{pred}` is not a predicate of the prepared program (neither in its rules, its base facts nor its declared predicates)"
    )]
    UnknownPredicate { pred: String },
}

impl EvalError {
    pub fn code(&self) -> &'static str {
        match self {
            EvalError::TooManyFacts { .. } => "fact-limit",
            EvalError::Timeout { .. } => "timeout",
            EvalError::ArityMismatch { .. } => "arity-mismatch",
            EvalError::UnknownPredicate { .. } => "unknown-predicate",
        }
    }
    pub fn hint(&self) -> &'static str {
        match self {
            EvalError::TooManyFacts { .. } => {
                "a rule may derive without bound (e.g. arithmetic in a recursive rule); \
                 if the result is really that large, raise the limit with --max-facts"
            }
            EvalError::Timeout { .. } => {
                "a rule may derive without bound or join too much; raise the limit with --timeout"
            }
            EvalError::ArityMismatch { .. } => {
                "the data and the rules must agree on the number of arguments"
            }
            EvalError::UnknownPredicate { .. } => {
                "a prepared program takes more facts only of the predicates it was prepared \
                 with; declare the predicate when preparing the program"
            }
        }
    }
}

impl From<&EvalError> for Diagnostic {
    fn from(e: &EvalError) -> Self {
        Diagnostic::error(e.code(), e.to_string()).hint(e.hint())
    }
}
