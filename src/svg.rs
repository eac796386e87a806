//! Small SVG helpers shared by the pictures of plans and trees: escaping, text widths
//! estimated without font metrics, truncation and wrapping of long labels.
//!
//! Both pictures are laid out here, without a graph layout engine, so that their size
//! is bounded: no side over [`MAX_SIDE`] pixels (what cairo and most viewers accept),
//! and no text under [`MIN_FONT`] pixels at 100 % zoom.

use std::fmt::Write as _;

/// The largest width or height of a picture, in pixels.
pub const MAX_SIDE: f64 = 16_384.0;

/// The smallest font size a picture uses, in pixels.
pub const MIN_FONT: f64 = 11.0;

/// The font family of every picture.
pub const FONT: &str = "DejaVu Sans, Verdana, Helvetica, Arial, sans-serif";

/// The estimated advance of one character, in ems, of [`FONT`] (wide enough for
/// identifiers of lowercase letters, digits and `_`).
const EM_PER_CHAR: f64 = 0.62;

/// Escapes text for SVG content and attribute values.
pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c if (c as u32) < 0x20 && c != '\t' => o.push(' '),
            c => o.push(c),
        }
    }
    o
}

/// The estimated width of `s` at font size `size`.
pub fn text_width(s: &str, size: f64) -> f64 {
    s.chars().count() as f64 * size * EM_PER_CHAR
}

/// `s` cut to at most `max` characters, ending with `…` when cut.
pub fn truncate(s: &str, max: usize) -> String {
    if s.chars().count() <= max {
        return s.to_string();
    }
    let mut o: String = s.chars().take(max.saturating_sub(1)).collect();
    o.push('…');
    o
}

/// `items` joined by `", "` into lines of at most `width` characters (a longer item
/// is truncated), after `prefix` on the first line, at most `max_lines` lines: the
/// last says `(+k more)` when some do not fit.
pub fn wrap(prefix: &str, items: &[&str], width: usize, max_lines: usize) -> Vec<String> {
    let len = |v: &[String]| v.iter().map(|p| p.chars().count() + 1).sum::<usize>();
    let mut lines: Vec<Vec<String>> = vec![Vec::new()];
    if !prefix.is_empty() {
        lines[0].push(prefix.to_string());
    }
    let mut shown = 0;
    for (i, item) in items.iter().enumerate() {
        let mut piece = truncate(item, width.saturating_sub(1).max(4));
        if i + 1 < items.len() {
            piece.push(',');
        }
        let cur = lines.last_mut().expect("one line");
        if cur.is_empty() || len(cur) + piece.chars().count() <= width {
            cur.push(piece);
        } else if lines.len() < max_lines {
            lines.push(vec![piece]);
        } else {
            break;
        }
        shown += 1;
    }
    if shown < items.len() {
        let cur = lines.last_mut().expect("one line");
        loop {
            let more = format!("(+{} more)", items.len() - shown);
            let owned = cur.len() - usize::from(lines_prefix(cur, prefix));
            if owned == 0 || len(cur) + more.len() <= width {
                cur.push(more);
                break;
            }
            cur.pop();
            shown -= 1;
        }
    }
    lines
        .into_iter()
        .filter(|l| !l.is_empty())
        .map(|l| l.join(" "))
        .collect()
}

/// Whether the line starts with the prefix (the first line only holds it).
fn lines_prefix(line: &[String], prefix: &str) -> bool {
    !prefix.is_empty() && line.first().is_some_and(|p| p == prefix)
}

/// The opening of a picture of `w` x `h` pixels on a white background, with the
/// arrowhead marker `#arrow`.
pub fn open(w: f64, h: f64, title: &str) -> String {
    let (w, h) = (w.ceil(), h.ceil());
    let mut o = String::new();
    let _ = writeln!(
        o,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"{FONT}\" font-size=\"{MIN_FONT}\">"
    );
    let _ = writeln!(o, "<title>{}</title>", esc(title));
    o.push_str(
        "<defs><marker id=\"arrow\" viewBox=\"0 0 10 10\" refX=\"10\" refY=\"5\" markerWidth=\"7\" markerHeight=\"7\" orient=\"auto-start-reverse\"><path d=\"M0,0 L10,5 L0,10 z\" fill=\"#555\"/></marker></defs>\n",
    );
    let _ = writeln!(
        o,
        "<rect x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"white\"/>"
    );
    o
}

/// A line of text at (`x`, `y`) (its baseline), `anchor` `start`, `middle` or `end`.
pub fn text(o: &mut String, x: f64, y: f64, size: f64, anchor: &str, extra: &str, s: &str) {
    let _ = writeln!(
        o,
        "<text x=\"{x:.1}\" y=\"{y:.1}\" font-size=\"{size}\" text-anchor=\"{anchor}\"{extra}>{}</text>",
        esc(s)
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_keeps_lines_short_and_counts_the_rest() {
        let items = ["alpha", "beta", "gamma", "delta", "epsilon", "zeta"];
        let l = wrap("", &items, 12, 2);
        assert_eq!(l.len(), 2, "{l:?}");
        assert!(l.iter().all(|x| x.chars().count() <= 12), "{l:?}");
        assert!(l[1].ends_with("more)"), "{l:?}");
        assert_eq!(wrap("", &["a", "b"], 20, 3), ["a, b"]);
        assert_eq!(wrap("parts:", &["a", "b"], 20, 3), ["parts: a, b"]);
        assert_eq!(truncate("abcdef", 4), "abc…");
        assert_eq!(esc("a<b & \"c\""), "a&lt;b &amp; &quot;c&quot;");
    }
}
