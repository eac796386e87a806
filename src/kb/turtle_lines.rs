//! Where a triple is written in a Turtle (or N-Triples) text: the line of its predicate
//! (or, for an object list spread over lines, of its object) inside the statement of its
//! subject. oxigraph's parser reports no position per triple, so the text is indexed
//! once per file (subject -> the line ranges of its statements) and a proof's base
//! facts are located from it; a triple the index cannot place gets no line.

use crate::fxhash::FxHashMap;
use oxigraph::model::{NamedOrBlankNode, Term, Triple};

use crate::vocab;

/// A file's text, indexed the first time a line is asked for: most loads show no
/// proof, and indexing a large file costs as much as parsing it.
#[derive(Debug)]
pub struct LazyIndex {
    text: String,
    prefixes: Vec<(String, String)>,
    index: std::sync::OnceLock<TurtleIndex>,
}

impl LazyIndex {
    pub fn new(text: String, prefixes: Vec<(String, String)>) -> LazyIndex {
        LazyIndex {
            text,
            prefixes,
            index: std::sync::OnceLock::new(),
        }
    }

    /// [`TurtleIndex::line_of`], indexing the text on first use.
    pub fn line_of(&self, t: &Triple) -> Option<usize> {
        self.index
            .get_or_init(|| TurtleIndex::new(&self.text, &self.prefixes))
            .line_of(t)
    }
}

/// The statements of one file's subjects, by subject IRI.
#[derive(Debug, Default)]
pub struct TurtleIndex {
    lines: Vec<String>,
    /// Subject IRI -> `(first line, last line)` (0-based) of each statement about it.
    blocks: FxHashMap<String, Vec<(usize, usize)>>,
    prefixes: Vec<(String, String)>,
}

/// `line` with a trailing comment removed (a `#` outside strings and IRIs).
fn code(line: &str) -> &str {
    let (mut in_str, mut in_iri, mut esc) = (false, false, false);
    for (i, c) in line.char_indices() {
        if esc {
            esc = false;
            continue;
        }
        match c {
            '\\' if in_str => esc = true,
            '"' if !in_iri => in_str = !in_str,
            '<' if !in_str => in_iri = true,
            '>' if !in_str => in_iri = false,
            '#' if !in_str && !in_iri => return &line[..i],
            _ => {}
        }
    }
    line
}

/// Whether `needle` occurs in `line` as a whole token.
fn has_token(line: &str, needle: &str) -> bool {
    let mut from = 0;
    while let Some(i) = line[from..].find(needle) {
        let start = from + i;
        let end = start + needle.len();
        let before = line[..start].chars().next_back();
        let after = line[end..].chars().next();
        let word = |c: char| c.is_alphanumeric() || c == '_' || c == ':' || c == '-';
        let quoted = needle.starts_with('"');
        if quoted || (!before.is_some_and(word) && !after.is_some_and(word)) {
            return true;
        }
        from = end;
    }
    false
}

impl TurtleIndex {
    /// Indexes `text`, whose prefixes are `prefixes`.
    pub fn new(text: &str, prefixes: &[(String, String)]) -> TurtleIndex {
        let lines: Vec<String> = text.lines().map(str::to_string).collect();
        let mut blocks: FxHashMap<String, Vec<(usize, usize)>> = FxHashMap::default();
        let mut open: Option<(Option<String>, usize)> = None;
        let mut long = false;
        for (n, line) in lines.iter().enumerate() {
            if line.matches("\"\"\"").count() % 2 == 1 {
                long = !long;
            }
            let body = code(line).trim_end();
            if open.is_none() {
                let t = body.trim_start();
                let lower = t.to_ascii_lowercase();
                if t.is_empty()
                    || t.starts_with('@')
                    || lower.starts_with("prefix ")
                    || lower.starts_with("base ")
                {
                    continue;
                }
                let token = t.split_whitespace().next().unwrap_or("");
                open = Some((expand(token, prefixes), n));
            }
            if !long && body.ends_with('.') && !body.ends_with("..") {
                if let Some((Some(s), start)) = open.take() {
                    blocks.entry(s).or_default().push((start, n));
                }
                open = None;
            }
        }
        if let Some((Some(s), start)) = open {
            blocks.entry(s).or_default().push((start, lines.len() - 1));
        }
        TurtleIndex {
            lines,
            blocks,
            prefixes: prefixes.to_vec(),
        }
    }

    /// The ways `iri` may be written here: `<iri>` and `prefix:local`.
    fn needles(&self, iri: &str) -> Vec<String> {
        let mut v = vec![format!("<{iri}>")];
        for (p, ns) in &self.prefixes {
            if let Some(local) = iri.strip_prefix(ns.as_str()) {
                v.push(format!("{p}:{local}"));
            }
        }
        v
    }

    /// The 1-based line of `t` in the text, if the index can place it.
    pub fn line_of(&self, t: &Triple) -> Option<usize> {
        let NamedOrBlankNode::NamedNode(s) = &t.subject else {
            return None;
        };
        let blocks = self.blocks.get(s.as_str())?;
        let mut preds = self.needles(t.predicate.as_str());
        if t.predicate.as_str() == vocab::RDF_TYPE {
            preds.push("a".into());
        }
        let objs: Vec<String> = match &t.object {
            Term::NamedNode(o) => self.needles(o.as_str()),
            Term::Literal(l) => vec![format!("\"{}\"", l.value()), l.value().to_string()],
            _ => Vec::new(),
        };
        let any = |line: &str, ns: &[String]| ns.iter().any(|n| has_token(line, n));
        let mut first_pred = None;
        for &(start, end) in blocks {
            for k in start..=end {
                let line = code(&self.lines[k]);
                if !any(line, &preds) {
                    continue;
                }
                first_pred.get_or_insert(k);
                // the object on the predicate's line, or on a continuation line of its
                // object list (before the next predicate)
                for j in k..=end {
                    let l = code(&self.lines[j]);
                    if j > k {
                        let t = l.trim_start();
                        let continues = t.starts_with(['"', ',', '<', '[', ']', '(', ')'])
                            || t.chars().next().is_some_and(|c| c.is_ascii_digit());
                        if !continues && !any(l, &objs) {
                            break;
                        }
                    }
                    if any(l, &objs) {
                        return Some(j + 1);
                    }
                }
            }
        }
        first_pred.or(blocks.first().map(|b| b.0)).map(|k| k + 1)
    }
}

/// The IRI a subject token stands for (`asm:x`, `<iri>`); blank nodes and unknown
/// prefixes give none.
fn expand(token: &str, prefixes: &[(String, String)]) -> Option<String> {
    let token = token.trim_end_matches([';', '.', ',']);
    if let Some(iri) = token.strip_prefix('<') {
        return iri.split('>').next().map(str::to_string);
    }
    let (p, local) = token.split_once(':')?;
    prefixes
        .iter()
        .find(|(n, _)| n == p)
        .map(|(_, ns)| format!("{ns}{local}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use oxigraph::model::{Literal, NamedNode};

    #[test]
    fn predicates_objects_and_object_lists_are_placed() {
        let text = "@prefix x: <http://x#> .\n\n# c\nx:a a x:K ;\n  x:p \"one\" ;\n  x:q \"two\" ,\n    \"three\" .\nx:b x:p x:a .\n";
        let pre = vec![("x".to_string(), "http://x#".to_string())];
        let ix = TurtleIndex::new(text, &pre);
        let n = |s: &str| NamedNode::new_unchecked(format!("http://x#{s}"));
        let lit = |s: &str| Term::Literal(Literal::new_simple_literal(s));
        let at = |s: &str, p: NamedNode, o: Term| ix.line_of(&Triple::new(n(s), p, o));
        assert_eq!(
            at(
                "a",
                NamedNode::new_unchecked(vocab::RDF_TYPE),
                n("K").into()
            ),
            Some(4)
        );
        assert_eq!(at("a", n("p"), lit("one")), Some(5));
        assert_eq!(at("a", n("q"), lit("two")), Some(6));
        assert_eq!(at("a", n("q"), lit("three")), Some(7));
        assert_eq!(at("b", n("p"), n("a").into()), Some(8));
        assert_eq!(at("c", n("p"), n("a").into()), None);
    }
}
