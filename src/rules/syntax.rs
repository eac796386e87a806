//! Lexer and parser of rule files (`.dl`), close to Nemo's `.rls`:
//!
//! ```text
//! @prefix m: <https://w3id.org/asmkb/mission/x#> .      % a comment
//! [fits] asm:fitsInto(?peg, ?hole) :- diameter(?peg, ?d), hole(?hole, ?h),
//!                                     ?gap = ?h - ?d, ?gap >= 0.0, ~blocked(?hole, _) .
//! edge(1, 2) .
//! ```
//!
//! The parser keeps going after an error: it records it and resynchronises at the next
//! `.` that ends a statement, so that one run reports all syntax errors.

use super::error::RuleError;
use super::term::{BinOp, CmpOp, Pred, Prefixes, Term};
use crate::diag::Location;

/// Maximum nesting depth of an expression (parentheses, unary operators, operator chains).
pub const MAX_EXPR_DEPTH: usize = 64;

#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Tok {
    AtPrefix,
    LangTag(String),
    Iri(String),
    PName(String, String),
    Ident(String),
    Var(String),
    Anon,
    Blank(String),
    Str(String),
    Int(i64),
    Dec(f64),
    RuleName(String),
    LParen,
    RParen,
    Comma,
    Dot,
    If,
    Tilde,
    Cmp(CmpOp),
    Plus,
    Minus,
    Star,
    Slash,
    DtSep,
    Eof,
}

impl Tok {
    fn describe(&self) -> String {
        match self {
            Tok::AtPrefix => "`@prefix`".into(),
            Tok::LangTag(l) => format!("language tag `@{l}`"),
            Tok::Iri(i) => format!("IRI `<{i}>`"),
            Tok::PName(p, l) => format!("`{p}:{l}`"),
            Tok::Ident(i) => format!("`{i}`"),
            Tok::Var(v) => format!("variable `?{v}`"),
            Tok::Anon => "`_`".into(),
            Tok::Blank(b) => format!("`_:{b}`"),
            Tok::Str(_) => "a string".into(),
            Tok::Int(i) => format!("`{i}`"),
            Tok::Dec(d) => format!("`{d}`"),
            Tok::RuleName(n) => format!("rule name `[{n}]`"),
            Tok::LParen => "`(`".into(),
            Tok::RParen => "`)`".into(),
            Tok::Comma => "`,`".into(),
            Tok::Dot => "`.`".into(),
            Tok::If => "`:-`".into(),
            Tok::Tilde => "`~`".into(),
            Tok::Cmp(op) => format!("`{}`", op.symbol()),
            Tok::Plus => "`+`".into(),
            Tok::Minus => "`-`".into(),
            Tok::Star => "`*`".into(),
            Tok::Slash => "`/`".into(),
            Tok::DtSep => "`^^`".into(),
            Tok::Eof => "the end of the file".into(),
        }
    }
}

#[derive(Debug, Clone)]
pub(crate) struct Token {
    pub tok: Tok,
    pub line: usize,
    pub col: usize,
}

fn syntax(file: &str, line: usize, col: usize, message: String, hint: &str) -> RuleError {
    RuleError::Syntax {
        loc: Location::new(file, line, col),
        message,
        hint: hint.to_string(),
    }
}

fn is_local_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.')
}

/// Splits `text` into tokens; lexical errors are pushed to `errors` and skipped.
pub(crate) fn lex(file: &str, text: &str, errors: &mut Vec<RuleError>) -> Vec<Token> {
    let chars: Vec<char> = text.chars().collect();
    let mut toks = Vec::new();
    let (mut i, mut line, mut col) = (0usize, 1usize, 1usize);
    // Advances over chars[i..j] (no newlines inside tokens except where handled).
    macro_rules! push {
        ($tok:expr, $len:expr) => {{
            let len = $len;
            toks.push(Token {
                tok: $tok,
                line,
                col,
            });
            i += len;
            col += len;
        }};
    }
    while i < chars.len() {
        let c = chars[i];
        let next = chars.get(i + 1).copied();
        match c {
            '\n' => {
                i += 1;
                line += 1;
                col = 1;
            }
            c if c.is_whitespace() => {
                i += 1;
                col += 1;
            }
            '%' => {
                while i < chars.len() && chars[i] != '\n' {
                    i += 1;
                }
            }
            '(' => push!(Tok::LParen, 1),
            ')' => push!(Tok::RParen, 1),
            ',' => push!(Tok::Comma, 1),
            '.' => push!(Tok::Dot, 1),
            '~' => push!(Tok::Tilde, 1),
            '+' => push!(Tok::Plus, 1),
            '-' => push!(Tok::Minus, 1),
            '*' => push!(Tok::Star, 1),
            '/' => push!(Tok::Slash, 1),
            '=' => push!(Tok::Cmp(CmpOp::Eq), 1),
            '!' if next == Some('=') => push!(Tok::Cmp(CmpOp::Ne), 2),
            '>' if next == Some('=') => push!(Tok::Cmp(CmpOp::Ge), 2),
            '>' => push!(Tok::Cmp(CmpOp::Gt), 1),
            '<' if next == Some('=') => push!(Tok::Cmp(CmpOp::Le), 2),
            '<' => {
                // An IRI starts with a letter, contains `:` and no white space.
                let mut j = i + 1;
                let mut iri = None;
                if next.is_some_and(|c| c.is_ascii_alphabetic()) {
                    while j < chars.len()
                        && !chars[j].is_whitespace()
                        && !matches!(
                            chars[j],
                            '>' | '<' | '"' | '{' | '}' | '|' | '^' | '`' | '\\'
                        )
                    {
                        j += 1;
                    }
                    if j < chars.len() && chars[j] == '>' {
                        let s: String = chars[i + 1..j].iter().collect();
                        if s.contains(':') {
                            iri = Some(s);
                        }
                    }
                }
                match iri {
                    Some(s) => push!(Tok::Iri(s), j + 1 - i),
                    None => push!(Tok::Cmp(CmpOp::Lt), 1),
                }
            }
            '^' if next == Some('^') => push!(Tok::DtSep, 2),
            ':' if next == Some('-') => push!(Tok::If, 2),
            ':' => {
                let mut j = i + 1;
                while j < chars.len() && is_local_char(chars[j]) {
                    j += 1;
                }
                while j > i + 1 && chars[j - 1] == '.' {
                    j -= 1;
                }
                let local: String = chars[i + 1..j].iter().collect();
                push!(Tok::PName(String::new(), local), j - i)
            }
            '@' => {
                let mut j = i + 1;
                while j < chars.len() && (chars[j].is_ascii_alphanumeric() || chars[j] == '-') {
                    j += 1;
                }
                let word: String = chars[i + 1..j].iter().collect();
                if word.is_empty() {
                    errors.push(syntax(
                        file,
                        line,
                        col,
                        "`@` must start `@prefix` or a language tag".into(),
                        "write `@prefix name: <iri> .`",
                    ));
                    i += 1;
                    col += 1;
                } else if word == "prefix" {
                    push!(Tok::AtPrefix, j - i)
                } else {
                    push!(Tok::LangTag(word), j - i)
                }
            }
            '?' => {
                let mut j = i + 1;
                while j < chars.len() && (chars[j].is_ascii_alphanumeric() || chars[j] == '_') {
                    j += 1;
                }
                let name: String = chars[i + 1..j].iter().collect();
                if name.is_empty() {
                    errors.push(syntax(
                        file,
                        line,
                        col,
                        "`?` must be followed by a variable name".into(),
                        "variables are written `?name` (letters, digits, `_`)",
                    ));
                    i += 1;
                    col += 1;
                } else if name == "_" {
                    push!(Tok::Anon, 2)
                } else {
                    push!(Tok::Var(name), j - i)
                }
            }
            '_' if next == Some(':') => {
                let mut j = i + 2;
                while j < chars.len() && is_local_char(chars[j]) {
                    j += 1;
                }
                while j > i + 2 && chars[j - 1] == '.' {
                    j -= 1;
                }
                let label: String = chars[i + 2..j].iter().collect();
                push!(Tok::Blank(label), j - i)
            }
            '_' if !next.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_') => {
                push!(Tok::Anon, 1)
            }
            '[' => {
                let mut j = i + 1;
                while j < chars.len() && chars[j] != ']' && chars[j] != '\n' {
                    j += 1;
                }
                if j < chars.len() && chars[j] == ']' {
                    let name: String = chars[i + 1..j]
                        .iter()
                        .collect::<String>()
                        .trim()
                        .to_string();
                    push!(Tok::RuleName(name), j + 1 - i)
                } else {
                    errors.push(syntax(
                        file,
                        line,
                        col,
                        "unterminated rule name".into(),
                        "a rule name is written `[name]` on one line before the rule",
                    ));
                    col += j - i;
                    i = j;
                }
            }
            '"' => {
                let (start_line, start_col) = (line, col);
                let mut s = String::new();
                let mut j = i + 1;
                let mut ok = false;
                while j < chars.len() {
                    match chars[j] {
                        '"' => {
                            ok = true;
                            j += 1;
                            break;
                        }
                        '\n' => break,
                        '\\' => {
                            let e = chars.get(j + 1).copied();
                            let simple = match e {
                                Some('n') => Some('\n'),
                                Some('t') => Some('\t'),
                                Some('r') => Some('\r'),
                                Some('"') => Some('"'),
                                Some('\'') => Some('\''),
                                Some('\\') => Some('\\'),
                                _ => None,
                            };
                            if let Some(ch) = simple {
                                s.push(ch);
                                j += 2;
                            } else if matches!(e, Some('u') | Some('U')) {
                                let n = if e == Some('u') { 4 } else { 8 };
                                let hex: String = chars
                                    [(j + 2).min(chars.len())..(j + 2 + n).min(chars.len())]
                                    .iter()
                                    .collect();
                                match u32::from_str_radix(&hex, 16).ok().and_then(char::from_u32) {
                                    Some(ch) if hex.len() == n => {
                                        s.push(ch);
                                        j += 2 + n;
                                    }
                                    _ => {
                                        errors.push(syntax(
                                            file,
                                            line,
                                            col + (j - i),
                                            format!("bad unicode escape `\\{}{hex}`", e.unwrap()),
                                            "write `\\uXXXX` or `\\UXXXXXXXX` with hexadecimal digits",
                                        ));
                                        j += 2;
                                    }
                                }
                            } else {
                                errors.push(syntax(
                                    file,
                                    line,
                                    col + (j - i),
                                    format!(
                                        "unknown escape `\\{}`",
                                        e.map(String::from).unwrap_or_default()
                                    ),
                                    "known escapes: \\n \\t \\r \\\" \\' \\\\ \\uXXXX",
                                ));
                                j += 2;
                            }
                        }
                        ch => {
                            s.push(ch);
                            j += 1;
                        }
                    }
                }
                let j = j.min(chars.len());
                if ok {
                    toks.push(Token {
                        tok: Tok::Str(s),
                        line: start_line,
                        col: start_col,
                    });
                } else {
                    errors.push(syntax(
                        file,
                        start_line,
                        start_col,
                        "unterminated string".into(),
                        "close the string with `\"` on the same line",
                    ));
                }
                col += j - i;
                i = j;
            }
            c if c.is_ascii_digit() => {
                let mut j = i;
                while j < chars.len() && chars[j].is_ascii_digit() {
                    j += 1;
                }
                let mut is_dec = false;
                if j + 1 < chars.len() && chars[j] == '.' && chars[j + 1].is_ascii_digit() {
                    is_dec = true;
                    j += 1;
                    while j < chars.len() && chars[j].is_ascii_digit() {
                        j += 1;
                    }
                }
                if j < chars.len() && matches!(chars[j], 'e' | 'E') {
                    let mut k = j + 1;
                    if k < chars.len() && matches!(chars[k], '+' | '-') {
                        k += 1;
                    }
                    if k < chars.len() && chars[k].is_ascii_digit() {
                        while k < chars.len() && chars[k].is_ascii_digit() {
                            k += 1;
                        }
                        is_dec = true;
                        j = k;
                    }
                }
                let s: String = chars[i..j].iter().collect();
                if is_dec {
                    match s.parse::<f64>() {
                        Ok(v) if v.is_finite() => push!(Tok::Dec(v), j - i),
                        _ => {
                            errors.push(syntax(
                                file,
                                line,
                                col,
                                format!("number `{s}` is out of range"),
                                "decimals must fit a 64-bit float",
                            ));
                            col += j - i;
                            i = j;
                        }
                    }
                } else {
                    match s.parse::<i64>() {
                        Ok(v) => push!(Tok::Int(v), j - i),
                        Err(_) => {
                            errors.push(syntax(
                                file,
                                line,
                                col,
                                format!("integer `{s}` is out of range"),
                                "integers must fit 64 bits; write a decimal (`1.0e30`) for larger numbers",
                            ));
                            col += j - i;
                            i = j;
                        }
                    }
                }
            }
            c if c.is_ascii_alphabetic() || c == '_' => {
                let mut j = i;
                while j < chars.len()
                    && (chars[j].is_ascii_alphanumeric() || chars[j] == '_' || chars[j] == '-')
                {
                    j += 1;
                }
                let word: String = chars[i..j].iter().collect();
                if j < chars.len() && chars[j] == ':' && chars.get(j + 1) != Some(&'-') {
                    let mut k = j + 1;
                    while k < chars.len() && is_local_char(chars[k]) {
                        k += 1;
                    }
                    while k > j + 1 && chars[k - 1] == '.' {
                        k -= 1;
                    }
                    let local: String = chars[j + 1..k].iter().collect();
                    push!(Tok::PName(word, local), k - i)
                } else {
                    push!(Tok::Ident(word), j - i)
                }
            }
            other => {
                errors.push(syntax(
                    file,
                    line,
                    col,
                    format!("unexpected character `{other}`"),
                    "rules are written `head(?x) :- body(?x), ... .`",
                ));
                i += 1;
                col += 1;
            }
        }
    }
    toks.push(Token {
        tok: Tok::Eof,
        line,
        col,
    });
    toks
}

// ---------------------------------------------------------------------------------------
// AST

#[derive(Debug, Clone)]
pub(crate) enum AstTerm {
    Var(String, Location),
    Anon(Location),
    Const(Term),
}

#[derive(Debug, Clone)]
pub(crate) struct AstAtom {
    pub pred: Pred,
    pub args: Vec<AstTerm>,
    pub loc: Location,
}

#[derive(Debug, Clone)]
pub(crate) enum AstExpr {
    Term(AstTerm),
    Neg(Box<AstExpr>),
    Abs(Box<AstExpr>),
    Bin(BinOp, Box<AstExpr>, Box<AstExpr>),
}

#[derive(Debug, Clone)]
pub(crate) enum AstLit {
    Pos(AstAtom),
    Neg(AstAtom),
    Cmp(AstExpr, CmpOp, AstExpr),
}

#[derive(Debug, Clone)]
pub(crate) struct AstRule {
    pub name: Option<String>,
    pub loc: Location,
    pub heads: Vec<AstAtom>,
    /// `None` for a fact (`head .`).
    pub body: Option<Vec<AstLit>>,
}

/// A parsed file: its statements and its final prefix table.
pub(crate) struct ParsedFile {
    pub rules: Vec<AstRule>,
    pub prefixes: Prefixes,
}

pub(crate) fn parse_file(file: &str, text: &str, errors: &mut Vec<RuleError>) -> ParsedFile {
    let toks = lex(file, text, errors);
    let mut p = Parser {
        file,
        toks,
        pos: 0,
        prefixes: Prefixes::new(),
        errors,
        bad: false,
    };
    let mut rules = Vec::new();
    while p.peek() != &Tok::Eof {
        p.bad = false;
        match p.statement() {
            Ok(Some(r)) if !p.bad => rules.push(r),
            Ok(_) => {}
            Err(()) => p.recover(),
        }
    }
    ParsedFile {
        rules,
        prefixes: p.prefixes,
    }
}

/// Parses one ground atom `pred(const, ...)`, optionally followed by `.`.
pub(crate) fn parse_ground_atom(
    file: &str,
    text: &str,
    prefixes: &Prefixes,
) -> Result<(Pred, Vec<Term>), RuleError> {
    let mut errors = Vec::new();
    let toks = lex(file, text, &mut errors);
    if let Some(e) = errors.into_iter().next() {
        return Err(e);
    }
    let mut errors = Vec::new();
    let mut p = Parser {
        file,
        toks,
        pos: 0,
        prefixes: prefixes.clone(),
        errors: &mut errors,
        bad: false,
    };
    let atom = p.atom();
    if atom.is_ok() {
        if p.peek() == &Tok::Dot {
            p.pos += 1;
        }
        if p.peek() != &Tok::Eof {
            let _ = p.unexpected::<()>("the end of the fact");
        }
    }
    if let Some(e) = errors.into_iter().next() {
        return Err(e);
    }
    let atom = atom.expect("an atom error is recorded");
    let mut args = Vec::new();
    for a in atom.args {
        match a {
            AstTerm::Const(t) => args.push(t),
            AstTerm::Var(_, loc) | AstTerm::Anon(loc) => {
                return Err(RuleError::Syntax {
                    loc,
                    message: "a fact has no variables".into(),
                    hint: "give a constant (IRI, string, number, true/false) for every argument"
                        .into(),
                });
            }
        }
    }
    Ok((atom.pred, args))
}

struct Parser<'a> {
    file: &'a str,
    toks: Vec<Token>,
    pos: usize,
    prefixes: Prefixes,
    errors: &'a mut Vec<RuleError>,
    /// The current statement had a non-syntax error (unknown prefix): drop it.
    bad: bool,
}

type PResult<T> = Result<T, ()>;

impl Parser<'_> {
    fn peek(&self) -> &Tok {
        &self.toks[self.pos].tok
    }
    fn peek_at(&self, k: usize) -> &Tok {
        &self.toks[(self.pos + k).min(self.toks.len() - 1)].tok
    }
    fn loc(&self) -> Location {
        let t = &self.toks[self.pos];
        Location::new(self.file, t.line, t.col)
    }
    fn bump(&mut self) -> Tok {
        let t = self.toks[self.pos].tok.clone();
        if self.pos + 1 < self.toks.len() {
            self.pos += 1;
        }
        t
    }
    fn unexpected<T>(&mut self, expected: &str) -> PResult<T> {
        let found = self.peek().describe();
        let hint = match self.peek() {
            Tok::Eof => "every rule and fact ends with `.`",
            Tok::Ident(w) if w.starts_with(|c: char| c.is_ascii_uppercase()) => {
                "variables start with `?` (`?x`); relation names start with a lowercase letter"
            }
            _ => "rules are written `[name] head(?x) :- body(?x), ~other(?x), ?x > 0 .`",
        };
        self.errors.push(RuleError::Syntax {
            loc: self.loc(),
            message: format!("expected {expected}, found {found}"),
            hint: hint.into(),
        });
        Err(())
    }
    fn expect(&mut self, tok: Tok, expected: &str) -> PResult<()> {
        if *self.peek() == tok {
            self.bump();
            Ok(())
        } else {
            self.unexpected(expected)
        }
    }
    /// Skips to just after the next `.` (or to the end).
    fn recover(&mut self) {
        while !matches!(self.bump(), Tok::Dot | Tok::Eof) {}
    }

    fn statement(&mut self) -> PResult<Option<AstRule>> {
        if *self.peek() == Tok::AtPrefix {
            self.bump();
            let Tok::PName(prefix, local) = self.peek().clone() else {
                return self.unexpected("a prefix name such as `asm:`");
            };
            if !local.is_empty() {
                return self.unexpected("a prefix name ending with `:`");
            }
            self.bump();
            let Tok::Iri(ns) = self.peek().clone() else {
                return self.unexpected("an IRI `<...>`");
            };
            self.bump();
            self.expect(Tok::Dot, "`.` after the prefix declaration")?;
            self.prefixes.insert(&prefix, &ns);
            return Ok(None);
        }
        let loc = self.loc();
        let name = if let Tok::RuleName(n) = self.peek().clone() {
            self.bump();
            Some(n)
        } else {
            None
        };
        let mut heads = vec![self.atom()?];
        while *self.peek() == Tok::Comma {
            self.bump();
            heads.push(self.atom()?);
        }
        let body = if *self.peek() == Tok::If {
            self.bump();
            let mut body = vec![self.literal()?];
            while *self.peek() == Tok::Comma {
                self.bump();
                body.push(self.literal()?);
            }
            self.expect(Tok::Dot, "`,` or `.`")?;
            Some(body)
        } else {
            self.expect(Tok::Dot, "`,`, `:-` or `.`")?;
            None
        };
        Ok(Some(AstRule {
            name,
            loc,
            heads,
            body,
        }))
    }

    fn resolve(&mut self, prefix: &str, local: &str, loc: Location) -> String {
        match self.prefixes.get(prefix) {
            Some(ns) => format!("{ns}{local}"),
            None => {
                self.errors.push(RuleError::UnknownPrefix {
                    loc,
                    prefix: prefix.to_string(),
                });
                self.bad = true;
                format!("{prefix}:{local}")
            }
        }
    }

    fn is_atom_start(&self) -> bool {
        let pred = match self.peek() {
            Tok::Iri(_) | Tok::PName(..) => true,
            Tok::Ident(w) => !matches!(w.as_str(), "abs" | "true" | "false"),
            _ => false,
        };
        pred && *self.peek_at(1) == Tok::LParen
    }

    fn atom(&mut self) -> PResult<AstAtom> {
        let loc = self.loc();
        let pred = match self.peek().clone() {
            Tok::Iri(i) => Pred::iri(&i),
            Tok::PName(p, l) => {
                let iri = self.resolve(&p, &l, loc.clone());
                Pred::iri(&iri)
            }
            Tok::Ident(w) => {
                if !w.starts_with(|c: char| c.is_ascii_lowercase() || c == '_') {
                    self.errors.push(RuleError::Syntax {
                        loc: loc.clone(),
                        message: format!(
                            "relation name `{w}` must start with a lowercase letter or `_`"
                        ),
                        hint: "internal relations are named like `must_precede` or `fits-into`; \
                               RDF properties are written as IRIs (`asm:hasFeature`)"
                            .into(),
                    });
                    return Err(());
                }
                Pred::name(&w)
            }
            _ => {
                return self
                    .unexpected("an atom such as `edge(?x, ?y)` or `asm:hasFeature(?p, ?f)`");
            }
        };
        self.bump();
        self.expect(Tok::LParen, "`(` after the predicate")?;
        let mut args = Vec::new();
        if *self.peek() != Tok::RParen {
            args.push(self.term()?);
            while *self.peek() == Tok::Comma {
                self.bump();
                args.push(self.term()?);
            }
        }
        self.expect(Tok::RParen, "`,` or `)`")?;
        Ok(AstAtom { pred, args, loc })
    }

    fn term(&mut self) -> PResult<AstTerm> {
        let loc = self.loc();
        match self.peek().clone() {
            Tok::Var(v) => {
                self.bump();
                Ok(AstTerm::Var(v, loc))
            }
            Tok::Anon => {
                self.bump();
                Ok(AstTerm::Anon(loc))
            }
            Tok::Minus => {
                self.bump();
                match self.peek().clone() {
                    Tok::Int(i) => {
                        self.bump();
                        Ok(AstTerm::Const(Term::Int(-i)))
                    }
                    Tok::Dec(d) => {
                        self.bump();
                        Ok(AstTerm::Const(Term::dec(-d)))
                    }
                    _ => self.unexpected("a number after `-`"),
                }
            }
            _ => {
                let t = self.constant()?;
                Ok(AstTerm::Const(t))
            }
        }
    }

    fn constant(&mut self) -> PResult<Term> {
        let loc = self.loc();
        match self.peek().clone() {
            Tok::Iri(i) => {
                self.bump();
                Ok(Term::iri(&i))
            }
            Tok::PName(p, l) => {
                self.bump();
                Ok(Term::iri(&self.resolve(&p, &l, loc)))
            }
            Tok::Int(i) => {
                self.bump();
                Ok(Term::Int(i))
            }
            Tok::Dec(d) => {
                self.bump();
                Ok(Term::dec(d))
            }
            Tok::Blank(b) => {
                self.bump();
                Ok(Term::Blank(b.as_str().into()))
            }
            Tok::Ident(w) if w == "true" || w == "false" => {
                self.bump();
                Ok(Term::Bool(w == "true"))
            }
            Tok::Str(s) => {
                self.bump();
                match self.peek().clone() {
                    Tok::DtSep => {
                        self.bump();
                        let dloc = self.loc();
                        let dt = match self.peek().clone() {
                            Tok::Iri(i) => i,
                            Tok::PName(p, l) => self.resolve(&p, &l, dloc),
                            _ => return self.unexpected("a datatype IRI after `^^`"),
                        };
                        self.bump();
                        Ok(Term::typed(&s, &dt))
                    }
                    Tok::LangTag(l) => {
                        self.bump();
                        Ok(Term::LangStr {
                            text: s.as_str().into(),
                            lang: l.as_str().into(),
                        })
                    }
                    _ => Ok(Term::string(&s)),
                }
            }
            _ => self.unexpected("a variable or a constant"),
        }
    }

    fn literal(&mut self) -> PResult<AstLit> {
        if *self.peek() == Tok::Tilde {
            self.bump();
            return Ok(AstLit::Neg(self.atom()?));
        }
        if self.is_atom_start() {
            return Ok(AstLit::Pos(self.atom()?));
        }
        let (lhs, _) = self.expr(0)?;
        let Tok::Cmp(op) = self.peek().clone() else {
            return self.unexpected("a comparison operator (`<`, `<=`, `=`, `!=`, `>=`, `>`)");
        };
        self.bump();
        let (rhs, _) = self.expr(0)?;
        Ok(AstLit::Cmp(lhs, op, rhs))
    }

    fn too_deep<T>(&mut self) -> PResult<T> {
        self.errors.push(RuleError::TooDeep {
            loc: self.loc(),
            limit: MAX_EXPR_DEPTH,
        });
        Err(())
    }

    /// Returns the expression and its depth.
    fn expr(&mut self, depth: usize) -> PResult<(AstExpr, usize)> {
        let (mut lhs, mut d) = self.mul(depth)?;
        while matches!(self.peek(), Tok::Plus | Tok::Minus) {
            let op = if self.bump() == Tok::Plus {
                BinOp::Add
            } else {
                BinOp::Sub
            };
            let (rhs, d2) = self.mul(depth)?;
            d = d.max(d2) + 1;
            if d > MAX_EXPR_DEPTH {
                return self.too_deep();
            }
            lhs = AstExpr::Bin(op, Box::new(lhs), Box::new(rhs));
        }
        Ok((lhs, d))
    }

    fn mul(&mut self, depth: usize) -> PResult<(AstExpr, usize)> {
        let (mut lhs, mut d) = self.unary(depth)?;
        while matches!(self.peek(), Tok::Star | Tok::Slash) {
            let op = if self.bump() == Tok::Star {
                BinOp::Mul
            } else {
                BinOp::Div
            };
            let (rhs, d2) = self.unary(depth)?;
            d = d.max(d2) + 1;
            if d > MAX_EXPR_DEPTH {
                return self.too_deep();
            }
            lhs = AstExpr::Bin(op, Box::new(lhs), Box::new(rhs));
        }
        Ok((lhs, d))
    }

    fn unary(&mut self, depth: usize) -> PResult<(AstExpr, usize)> {
        if depth >= MAX_EXPR_DEPTH {
            return self.too_deep();
        }
        match self.peek().clone() {
            Tok::Minus => {
                self.bump();
                match self.peek().clone() {
                    Tok::Int(i) => {
                        self.bump();
                        Ok((AstExpr::Term(AstTerm::Const(Term::Int(-i))), 1))
                    }
                    Tok::Dec(v) => {
                        self.bump();
                        Ok((AstExpr::Term(AstTerm::Const(Term::dec(-v))), 1))
                    }
                    _ => {
                        let (e, d) = self.unary(depth + 1)?;
                        Ok((AstExpr::Neg(Box::new(e)), d + 1))
                    }
                }
            }
            Tok::LParen => {
                self.bump();
                let (e, d) = self.expr(depth + 1)?;
                self.expect(Tok::RParen, "`)`")?;
                Ok((e, d))
            }
            Tok::Ident(w) if w == "abs" => {
                self.bump();
                self.expect(Tok::LParen, "`(` after `abs`")?;
                let (e, d) = self.expr(depth + 1)?;
                self.expect(Tok::RParen, "`)`")?;
                Ok((AstExpr::Abs(Box::new(e)), d + 1))
            }
            _ => Ok((AstExpr::Term(self.term()?), 1)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn toks(s: &str) -> Vec<Tok> {
        let mut e = Vec::new();
        let t = lex("t.dl", s, &mut e);
        assert!(e.is_empty(), "{e:?}");
        t.into_iter().map(|t| t.tok).collect()
    }

    #[test]
    fn lexes_iris_and_comparisons() {
        assert_eq!(
            toks("<http://x/y> ?a<?b ?a <= 3"),
            vec![
                Tok::Iri("http://x/y".into()),
                Tok::Var("a".into()),
                Tok::Cmp(CmpOp::Lt),
                Tok::Var("b".into()),
                Tok::Var("a".into()),
                Tok::Cmp(CmpOp::Le),
                Tok::Int(3),
                Tok::Eof
            ]
        );
    }

    #[test]
    fn lexes_numbers_and_dots() {
        assert_eq!(
            toks("p(6.0, -0.5, 7)."),
            vec![
                Tok::Ident("p".into()),
                Tok::LParen,
                Tok::Dec(6.0),
                Tok::Comma,
                Tok::Minus,
                Tok::Dec(0.5),
                Tok::Comma,
                Tok::Int(7),
                Tok::RParen,
                Tok::Dot,
                Tok::Eof
            ]
        );
        assert_eq!(
            toks("?x > 6."),
            vec![
                Tok::Var("x".into()),
                Tok::Cmp(CmpOp::Gt),
                Tok::Int(6),
                Tok::Dot,
                Tok::Eof
            ]
        );
    }

    #[test]
    fn lexes_pnames_strings_and_names() {
        assert_eq!(
            toks("asm:hasFeature kb:tile-with-hole. m: \"a\\\"b\" [my rule] fits-into _ ?_ :-"),
            vec![
                Tok::PName("asm".into(), "hasFeature".into()),
                Tok::PName("kb".into(), "tile-with-hole".into()),
                Tok::Dot,
                Tok::PName("m".into(), "".into()),
                Tok::Str("a\"b".into()),
                Tok::RuleName("my rule".into()),
                Tok::Ident("fits-into".into()),
                Tok::Anon,
                Tok::Anon,
                Tok::If,
                Tok::Eof
            ]
        );
    }

    #[test]
    fn parses_rule_with_everything() {
        let mut e = Vec::new();
        let f = parse_file(
            "t.dl",
            "@prefix ex: <http://ex.org/> .\n\
             [r1] ex:p(?x, ?y), q(?x) :- ex:r(?x, ?z), ~s(?z, _), ?y = abs(?z - 1) * 2, ?y >= 0.5 .\n\
             fact(\"s\", 1, true, ex:a) .",
            &mut e,
        );
        assert!(e.is_empty(), "{e:?}");
        assert_eq!(f.rules.len(), 2);
        let r = &f.rules[0];
        assert_eq!(r.name.as_deref(), Some("r1"));
        assert_eq!(r.heads.len(), 2);
        assert_eq!(r.heads[0].pred, Pred::iri("http://ex.org/p"));
        let body = r.body.as_ref().unwrap();
        assert_eq!(body.len(), 4);
        assert!(matches!(body[1], AstLit::Neg(_)));
        assert!(matches!(body[2], AstLit::Cmp(_, CmpOp::Eq, _)));
        assert!(f.rules[1].body.is_none());
    }

    #[test]
    fn recovers_after_errors() {
        let mut e = Vec::new();
        let f = parse_file(
            "t.dl",
            "p(?x) :- q(?x) ?x .\nr(1) .\ns(?y :- t(?y) .\nu(2) .",
            &mut e,
        );
        assert_eq!(e.len(), 2, "{e:?}");
        assert_eq!(e[0].location().line, 1);
        assert_eq!(e[1].location().line, 3);
        assert_eq!(f.rules.len(), 2);
    }

    #[test]
    fn deep_nesting_is_an_error_not_a_crash() {
        let n = 100_000;
        let text = format!(
            "p(?y) :- q(?x), ?y = {}?x{} .",
            "(".repeat(n),
            ")".repeat(n)
        );
        let mut e = Vec::new();
        parse_file("t.dl", &text, &mut e);
        assert_eq!(e.len(), 1);
        assert_eq!(e[0].code(), "nesting-too-deep");
        let chain = format!("p(?y) :- q(?x), ?y = ?x{} .", " + 1".repeat(n));
        let mut e = Vec::new();
        parse_file("t.dl", &chain, &mut e);
        assert_eq!(e[0].code(), "nesting-too-deep");
    }

    #[test]
    fn ground_atom() {
        let (p, args) = parse_ground_atom(
            "<fact>",
            "asm:applicableSkill(<https://w3id.org/asmkb/mission/paper-example#a1>, asm:screw)",
            &Prefixes::new(),
        )
        .unwrap();
        assert_eq!(
            p,
            Pred::iri("https://w3id.org/asmkb/ontology#applicableSkill")
        );
        assert_eq!(args[1], Term::iri("https://w3id.org/asmkb/ontology#screw"));
        assert!(parse_ground_atom("<fact>", "p(?x)", &Prefixes::new()).is_err());
        assert!(parse_ground_atom("<fact>", "p(1) q", &Prefixes::new()).is_err());
        assert_eq!(
            parse_ground_atom("<fact>", "p(\"6.0\"^^xsd:decimal, -2)", &Prefixes::new())
                .unwrap()
                .1,
            vec![Term::dec(6.0), Term::Int(-2)]
        );
    }
}
