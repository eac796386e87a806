//! Terms, predicates, prefixes, numbers, rows and interning.
//!
//! Everything the engine joins on is a `u32` id handed out by [`Interner`]; a fact is a
//! [`Row`] of ids. Numbers keep their RDF kind (`Int` for `xsd:integer`, `Dec` for
//! `xsd:decimal`): `6` and `6.0` are different terms (they do not join), but comparisons
//! and arithmetic treat them as the same number.

use std::fmt;
use std::hash::{Hash, Hasher};
use std::sync::Arc;

pub const RDF: &str = "http://www.w3.org/1999/02/22-rdf-syntax-ns#";
pub const RDFS: &str = "http://www.w3.org/2000/01/rdf-schema#";
pub const OWL: &str = "http://www.w3.org/2002/07/owl#";
pub const XSD: &str = "http://www.w3.org/2001/XMLSchema#";
pub const ASM: &str = "https://w3id.org/asmkb/ontology#";
pub const KB: &str = "https://w3id.org/asmkb/kb#";

/// An `f64` with a total order, equality and hash (`-0.0` is `0.0`, NaN is not allowed
/// in terms: arithmetic that would produce it yields no result).
#[derive(Clone, Copy, Debug)]
pub struct Decimal(f64);

impl Decimal {
    pub fn new(v: f64) -> Self {
        Decimal(if v == 0.0 { 0.0 } else { v })
    }
    pub fn get(self) -> f64 {
        self.0
    }
}

impl PartialEq for Decimal {
    fn eq(&self, other: &Self) -> bool {
        self.0.to_bits() == other.0.to_bits()
    }
}
impl Eq for Decimal {}
impl PartialOrd for Decimal {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Decimal {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}
impl Hash for Decimal {
    fn hash<H: Hasher>(&self, state: &mut H) {
        self.0.to_bits().hash(state)
    }
}
impl fmt::Display for Decimal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = format!("{}", self.0);
        if s.contains(['.', 'e', 'E', 'i', 'N']) {
            f.write_str(&s)
        } else {
            write!(f, "{s}.0")
        }
    }
}

/// A constant: an RDF term or a plain value of an internal relation.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Term {
    Iri(Arc<str>),
    /// A blank node label (without `_:`).
    Blank(Arc<str>),
    /// A plain string (`xsd:string`).
    Str(Arc<str>),
    /// `xsd:integer` (and the other integer types, when they fit).
    Int(i64),
    /// `xsd:decimal` / `xsd:double`.
    Dec(Decimal),
    Bool(bool),
    /// A literal of any other datatype (full datatype IRI).
    Typed {
        lexical: Arc<str>,
        datatype: Arc<str>,
    },
    LangStr {
        text: Arc<str>,
        lang: Arc<str>,
    },
}

impl Term {
    pub fn iri(s: &str) -> Term {
        Term::Iri(Arc::from(s))
    }
    pub fn string(s: &str) -> Term {
        Term::Str(Arc::from(s))
    }
    pub fn dec(v: f64) -> Term {
        Term::Dec(Decimal::new(v))
    }

    /// The numeric value, for `Int` and `Dec`.
    pub fn as_num(&self) -> Option<Num> {
        match self {
            Term::Int(i) => Some(Num::Int(*i)),
            Term::Dec(d) => Some(Num::Dec(d.get())),
            _ => None,
        }
    }

    /// Normalises a typed literal of a well-known datatype into `Int`, `Dec`, `Bool` or
    /// `Str` when its lexical form is valid; otherwise keeps it typed.
    pub fn typed(lexical: &str, datatype: &str) -> Term {
        if let Some(local) = datatype.strip_prefix(XSD) {
            match local {
                "string" => return Term::string(lexical),
                "boolean" => match lexical {
                    "true" | "1" => return Term::Bool(true),
                    "false" | "0" => return Term::Bool(false),
                    _ => {}
                },
                "integer" | "int" | "long" | "short" | "byte" | "nonNegativeInteger"
                | "positiveInteger" | "negativeInteger" | "nonPositiveInteger" | "unsignedInt"
                | "unsignedLong" | "unsignedShort" | "unsignedByte" => {
                    if let Ok(i) = lexical.trim_start_matches('+').parse::<i64>() {
                        return Term::Int(i);
                    }
                }
                "decimal" | "double" | "float" => {
                    if let Ok(v) = lexical.parse::<f64>()
                        && v.is_finite()
                    {
                        return Term::dec(v);
                    }
                }
                _ => {}
            }
        }
        Term::Typed {
            lexical: Arc::from(lexical),
            datatype: Arc::from(datatype),
        }
    }

    /// Displays the term, compacting IRIs with `prefixes`.
    pub fn display<'a>(&'a self, prefixes: &'a Prefixes) -> TermDisplay<'a> {
        TermDisplay {
            term: self,
            prefixes,
        }
    }
}

pub struct TermDisplay<'a> {
    term: &'a Term,
    prefixes: &'a Prefixes,
}

pub(crate) fn write_iri(f: &mut fmt::Formatter<'_>, iri: &str, prefixes: &Prefixes) -> fmt::Result {
    match prefixes.compact(iri) {
        Some((p, local)) => write!(f, "{p}:{local}"),
        None => write!(f, "<{iri}>"),
    }
}

pub(crate) fn write_string(f: &mut fmt::Formatter<'_>, s: &str) -> fmt::Result {
    f.write_str("\"")?;
    for c in s.chars() {
        match c {
            '"' => f.write_str("\\\"")?,
            '\\' => f.write_str("\\\\")?,
            '\n' => f.write_str("\\n")?,
            '\r' => f.write_str("\\r")?,
            '\t' => f.write_str("\\t")?,
            c => write!(f, "{c}")?,
        }
    }
    f.write_str("\"")
}

impl fmt::Display for TermDisplay<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.term {
            Term::Iri(i) => write_iri(f, i, self.prefixes),
            Term::Blank(b) => write!(f, "_:{b}"),
            Term::Str(s) => write_string(f, s),
            Term::Int(i) => write!(f, "{i}"),
            Term::Dec(d) => write!(f, "{d}"),
            Term::Bool(b) => write!(f, "{b}"),
            Term::Typed { lexical, datatype } => {
                write_string(f, lexical)?;
                f.write_str("^^")?;
                write_iri(f, datatype, self.prefixes)
            }
            Term::LangStr { text, lang } => {
                write_string(f, text)?;
                write!(f, "@{lang}")
            }
        }
    }
}

/// A predicate: an RDF property (arity 2, read from and written to the triple store) or
/// an internal relation of the rule program (any fixed arity).
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Pred {
    Iri(Arc<str>),
    Name(Arc<str>),
}

impl Pred {
    pub fn iri(s: &str) -> Pred {
        Pred::Iri(Arc::from(s))
    }
    pub fn name(s: &str) -> Pred {
        Pred::Name(Arc::from(s))
    }
    pub fn display<'a>(&'a self, prefixes: &'a Prefixes) -> PredDisplay<'a> {
        PredDisplay {
            pred: self,
            prefixes,
        }
    }
}

pub struct PredDisplay<'a> {
    pred: &'a Pred,
    prefixes: &'a Prefixes,
}

impl fmt::Display for PredDisplay<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.pred {
            Pred::Iri(i) => write_iri(f, i, self.prefixes),
            Pred::Name(n) => f.write_str(n),
        }
    }
}

/// Formats `pred(arg, ...)` with compacted IRIs.
pub fn format_fact(pred: &Pred, args: &[Term], prefixes: &Prefixes) -> String {
    let mut s = pred.display(prefixes).to_string();
    s.push('(');
    for (i, a) in args.iter().enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        s.push_str(&a.display(prefixes).to_string());
    }
    s.push(')');
    s
}

/// Prefix declarations: the predeclared `rdf: rdfs: owl: xsd: asm: kb:` plus any others.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Prefixes {
    entries: Vec<(String, String)>,
}

impl Default for Prefixes {
    fn default() -> Self {
        let mut p = Prefixes {
            entries: Vec::new(),
        };
        for (k, v) in [
            ("rdf", RDF),
            ("rdfs", RDFS),
            ("owl", OWL),
            ("xsd", XSD),
            ("asm", ASM),
            ("kb", KB),
        ] {
            p.insert(k, v);
        }
        p
    }
}

impl Prefixes {
    /// The predeclared prefixes.
    pub fn new() -> Self {
        Self::default()
    }
    /// No prefixes at all.
    pub fn empty() -> Self {
        Prefixes {
            entries: Vec::new(),
        }
    }
    /// Declares (or redeclares) `prefix` (without the colon).
    pub fn insert(&mut self, prefix: &str, namespace: &str) {
        if let Some(e) = self.entries.iter_mut().find(|(p, _)| p == prefix) {
            e.1 = namespace.to_string();
        } else {
            self.entries
                .push((prefix.to_string(), namespace.to_string()));
        }
    }
    pub fn get(&self, prefix: &str) -> Option<&str> {
        self.entries
            .iter()
            .find(|(p, _)| p == prefix)
            .map(|(_, n)| n.as_str())
    }
    pub fn iter(&self) -> impl Iterator<Item = (&str, &str)> {
        self.entries.iter().map(|(p, n)| (p.as_str(), n.as_str()))
    }
    /// The longest namespace that `iri` starts with and whose remainder is a valid local
    /// name.
    pub fn compact<'a>(&self, iri: &'a str) -> Option<(&str, &'a str)> {
        let mut best: Option<(&str, &'a str)> = None;
        for (p, ns) in &self.entries {
            if let Some(local) = iri.strip_prefix(ns.as_str())
                && is_local_name(local)
                && best.is_none_or(|(_, l)| local.len() < l.len())
            {
                best = Some((p.as_str(), local));
            }
        }
        best
    }
}

/// Local names the rule lexer reads back: `[A-Za-z0-9_]` first, then also `-` and `.`,
/// not ending with `.`; empty is allowed (`m:`).
pub(crate) fn is_local_name(s: &str) -> bool {
    if s.is_empty() {
        return true;
    }
    let first = s.chars().next().unwrap();
    (first.is_ascii_alphanumeric() || first == '_')
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
        && !s.ends_with('.')
}

// ---------------------------------------------------------------------------------------
// Numbers

/// A number during arithmetic and comparison.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Num {
    Int(i64),
    Dec(f64),
}

impl Num {
    pub fn as_f64(self) -> f64 {
        match self {
            Num::Int(i) => i as f64,
            Num::Dec(d) => d,
        }
    }
    pub fn to_term(self) -> Term {
        match self {
            Num::Int(i) => Term::Int(i),
            Num::Dec(d) => Term::dec(d),
        }
    }
    pub fn cmp_num(self, other: Num) -> std::cmp::Ordering {
        match (self, other) {
            (Num::Int(a), Num::Int(b)) => a.cmp(&b),
            (a, b) => a.as_f64().total_cmp(&b.as_f64()),
        }
    }
}

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Num::Int(i) => write!(f, "{i}"),
            Num::Dec(d) => write!(f, "{}", Decimal::new(*d)),
        }
    }
}

/// Rounds to `digits` decimal places (through the shortest decimal printing, so that
/// the result is the `f64` nearest to the rounded decimal).
fn round_places(v: f64, digits: i32) -> f64 {
    let d = digits.clamp(0, 340) as usize;
    format!("{v:.d$}").parse().unwrap_or(v)
}

fn round_significant(v: f64) -> f64 {
    format!("{v:.14e}").parse().unwrap_or(v)
}

fn finite(v: f64) -> Option<Num> {
    v.is_finite().then_some(Num::Dec(v))
}

/// Binary arithmetic operators.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
}

impl BinOp {
    pub fn symbol(self) -> &'static str {
        match self {
            BinOp::Add => "+",
            BinOp::Sub => "-",
            BinOp::Mul => "*",
            BinOp::Div => "/",
        }
    }

    /// Applies the operator. Integers stay integers (overflow gives no result); `/` of
    /// integers is an integer when exact, a decimal otherwise; division by zero gives no
    /// result. Decimal results are rounded to 15 significant digits (relative to the
    /// larger operand for `+` and `-`), so that `6.1 - 6.0` is `0.1`.
    pub fn apply(self, a: Num, b: Num) -> Option<Num> {
        if let (Num::Int(x), Num::Int(y)) = (a, b) {
            return match self {
                BinOp::Add => x.checked_add(y).map(Num::Int),
                BinOp::Sub => x.checked_sub(y).map(Num::Int),
                BinOp::Mul => x.checked_mul(y).map(Num::Int),
                BinOp::Div => {
                    if y == 0 {
                        None
                    } else if x.checked_rem(y) == Some(0) {
                        x.checked_div(y).map(Num::Int)
                    } else {
                        finite(round_significant(x as f64 / y as f64))
                    }
                }
            };
        }
        let (x, y) = (a.as_f64(), b.as_f64());
        match self {
            BinOp::Add | BinOp::Sub => {
                let r = if self == BinOp::Add { x + y } else { x - y };
                let scale = x.abs().max(y.abs());
                if scale == 0.0 || !r.is_finite() {
                    return finite(r);
                }
                let places = 14 - scale.log10().floor() as i32;
                finite(round_places(r, places))
            }
            BinOp::Mul => finite(round_significant(x * y)),
            BinOp::Div => {
                if y == 0.0 {
                    None
                } else {
                    finite(round_significant(x / y))
                }
            }
        }
    }
}

/// Comparison operators.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CmpOp {
    Lt,
    Le,
    Eq,
    Ne,
    Ge,
    Gt,
}

impl CmpOp {
    pub fn symbol(self) -> &'static str {
        match self {
            CmpOp::Lt => "<",
            CmpOp::Le => "<=",
            CmpOp::Eq => "=",
            CmpOp::Ne => "!=",
            CmpOp::Ge => ">=",
            CmpOp::Gt => ">",
        }
    }
    pub fn holds(self, ord: std::cmp::Ordering) -> bool {
        use std::cmp::Ordering::*;
        match self {
            CmpOp::Lt => ord == Less,
            CmpOp::Le => ord != Greater,
            CmpOp::Eq => ord == Equal,
            CmpOp::Ne => ord != Equal,
            CmpOp::Ge => ord != Less,
            CmpOp::Gt => ord == Greater,
        }
    }
}

// ---------------------------------------------------------------------------------------
// Rows and interning

const INLINE: usize = 5;

/// A tuple of interned ids.
///
/// Tuples of up to five ids are stored inline (no allocation, 24 bytes, cheap to
/// clone), zero-padded, longer ones behind a shared pointer. Five, not three: the
/// intermediate bindings of three-atom rules are four or five ids wide, and at 10,000
/// parts hundreds of thousands of them are sorted per evaluation, which behind a
/// pointer cost an allocation each and a pointer chase per comparison. The order is
/// the lexicographic order of the id slices (what the prefix lookups of the model rely
/// on); two inline rows compare as a `u128` and a `u32` each (zero padding keeps that
/// lexicographic, the length breaks ties), which is what makes datafrog's sorting,
/// merging and galloping fast.
#[derive(Clone, PartialEq, Eq)]
pub(crate) enum Row {
    Inline { len: u8, ids: [u32; INLINE] },
    Heap(Arc<Vec<u32>>),
}

impl Row {
    pub(crate) fn from_slice(s: &[u32]) -> Row {
        if s.len() <= INLINE {
            let mut ids = [0; INLINE];
            ids[..s.len()].copy_from_slice(s);
            Row::Inline {
                len: s.len() as u8,
                ids,
            }
        } else {
            Row::Heap(Arc::new(s.to_vec()))
        }
    }

    /// Builds a row from `n` ids given by `f(i)`.
    #[inline]
    pub(crate) fn build(n: usize, mut f: impl FnMut(usize) -> u32) -> Row {
        if n <= INLINE {
            let mut ids = [0; INLINE];
            for (i, slot) in ids.iter_mut().enumerate().take(n) {
                *slot = f(i);
            }
            Row::Inline { len: n as u8, ids }
        } else {
            Row::Heap(Arc::new((0..n).map(f).collect()))
        }
    }

    #[inline]
    pub(crate) fn as_slice(&self) -> &[u32] {
        match self {
            Row::Inline { len, ids } => &ids[..*len as usize],
            Row::Heap(h) => h.as_slice(),
        }
    }

    #[inline]
    pub(crate) fn get(&self, i: usize) -> u32 {
        self.as_slice()[i]
    }

    pub(crate) fn len(&self) -> usize {
        self.as_slice().len()
    }
}

#[inline]
fn wide(ids: &[u32; INLINE]) -> (u128, u32) {
    (
        (u128::from(ids[0]) << 96)
            | (u128::from(ids[1]) << 64)
            | (u128::from(ids[2]) << 32)
            | u128::from(ids[3]),
        ids[4],
    )
}

impl Ord for Row {
    #[inline]
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        match (self, other) {
            (Row::Inline { len: a, ids: x }, Row::Inline { len: b, ids: y }) => {
                wide(x).cmp(&wide(y)).then(a.cmp(b))
            }
            _ => self.as_slice().cmp(other.as_slice()),
        }
    }
}

impl Hash for Row {
    #[inline]
    fn hash<H: Hasher>(&self, state: &mut H) {
        match self {
            Row::Inline { len, ids } => {
                state.write_u64(u64::from(ids[0]) | (u64::from(ids[1]) << 32));
                state.write_u64(u64::from(ids[2]) | (u64::from(ids[3]) << 32));
                state.write_u64(u64::from(ids[4]) | (u64::from(*len) << 32));
            }
            Row::Heap(h) => {
                for &x in h.iter() {
                    state.write_u32(x);
                }
                state.write_u8(0xff);
            }
        }
    }
}

pub(crate) use crate::fxhash::FxHashMap as FxMap;

impl PartialOrd for Row {
    #[inline]
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl fmt::Debug for Row {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}", self.as_slice())
    }
}

/// Maps terms to dense `u32` ids and back.
#[derive(Clone, Default, Debug)]
pub(crate) struct Interner {
    terms: Vec<Term>,
    ids: FxMap<Term, u32>,
}

impl Interner {
    pub(crate) fn intern(&mut self, t: &Term) -> u32 {
        if let Some(&id) = self.ids.get(t) {
            return id;
        }
        let id = u32::try_from(self.terms.len()).expect("more than 4 billion distinct terms");
        self.terms.push(t.clone());
        self.ids.insert(t.clone(), id);
        id
    }
    pub(crate) fn get(&self, t: &Term) -> Option<u32> {
        self.ids.get(t).copied()
    }
    pub(crate) fn term(&self, id: u32) -> &Term {
        &self.terms[id as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimal_display_keeps_a_point() {
        assert_eq!(Term::dec(6.0).display(&Prefixes::new()).to_string(), "6.0");
        assert_eq!(
            Term::dec(-0.5).display(&Prefixes::new()).to_string(),
            "-0.5"
        );
        assert_eq!(Decimal::new(-0.0), Decimal::new(0.0));
    }

    #[test]
    fn arithmetic() {
        let sub = BinOp::Sub.apply(Num::Dec(6.1), Num::Dec(6.0)).unwrap();
        assert_eq!(sub, Num::Dec(0.1));
        assert_eq!(
            BinOp::Add.apply(Num::Int(2), Num::Int(3)),
            Some(Num::Int(5))
        );
        assert_eq!(
            BinOp::Div.apply(Num::Int(6), Num::Int(3)),
            Some(Num::Int(2))
        );
        assert_eq!(
            BinOp::Div.apply(Num::Int(1), Num::Int(4)),
            Some(Num::Dec(0.25))
        );
        assert_eq!(BinOp::Div.apply(Num::Int(1), Num::Int(0)), None);
        assert_eq!(BinOp::Add.apply(Num::Int(i64::MAX), Num::Int(1)), None);
        assert_eq!(
            BinOp::Mul.apply(Num::Int(2), Num::Dec(0.5)),
            Some(Num::Dec(1.0))
        );
        assert_eq!(
            Num::Int(6).cmp_num(Num::Dec(6.0)),
            std::cmp::Ordering::Equal
        );
    }

    #[test]
    fn compaction() {
        let p = Prefixes::new();
        assert_eq!(p.compact(&format!("{ASM}screw")), Some(("asm", "screw")));
        assert_eq!(p.compact("http://example.org/x"), None);
        assert_eq!(p.compact(&format!("{ASM}a b")), None);
        assert_eq!(
            Term::iri(&format!("{KB}tile-with-hole"))
                .display(&p)
                .to_string(),
            "kb:tile-with-hole"
        );
    }

    #[test]
    fn typed_literals_normalise() {
        assert_eq!(Term::typed("6.0", &format!("{XSD}decimal")), Term::dec(6.0));
        assert_eq!(Term::typed("7", &format!("{XSD}integer")), Term::Int(7));
        assert_eq!(
            Term::typed("true", &format!("{XSD}boolean")),
            Term::Bool(true)
        );
        assert!(matches!(
            Term::typed("2020-01-01", &format!("{XSD}date")),
            Term::Typed { .. }
        ));
    }

    #[test]
    fn rows() {
        assert_eq!(std::mem::size_of::<Row>(), 24);
        let r = Row::from_slice(&[1, 2]);
        assert_eq!(r.as_slice(), &[1, 2]);
        let big = Row::from_slice(&[1, 2, 3, 4, 5]);
        assert_eq!(big.len(), 5);
        assert!(Row::from_slice(&[1, 2]) < Row::from_slice(&[1, 3]));
        assert!(Row::from_slice(&[1, 9]) < Row::from_slice(&[2, 0]));
        // The order is the slice order, across lengths and representations.
        let rows: Vec<Vec<u32>> = vec![
            vec![],
            vec![0],
            vec![0, 0],
            vec![1],
            vec![1, 0],
            vec![1, 0, 3],
            vec![1, 2, 3],
            vec![1, 2, 3, 0],
            vec![1, 2, 3, 4],
            vec![1, 2, 3, 4, 0],
            vec![1, 2, 3, 5],
            vec![1, 2, 4],
            vec![5],
            vec![u32::MAX, 0, 0, 0, 1],
        ];
        for a in &rows {
            for b in &rows {
                assert_eq!(
                    Row::from_slice(a).cmp(&Row::from_slice(b)),
                    a.cmp(b),
                    "{a:?} {b:?}"
                );
            }
        }
    }
}
