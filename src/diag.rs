//! Shared diagnostic type: every module's error enum converts into [`Diagnostic`]
//! so that the CLI can print all problems of one run in one format:
//!
//! ```text
//! examples/bad.yaml:4:7: error[unknown-part-type]: unknown part type `scrw0`
//!   hint: did you mean `screw0`? Known part types are listed by `asmkb query ...`
//! ```

use std::fmt;
use std::path::Path;
use std::sync::Arc;

/// A position in a source file (1-based line and column, in characters).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Location {
    /// The file as the user named it (not canonicalized), or a pseudo-name such as
    /// `<query>`; shared, since every triple of a mission carries its file.
    pub file: Arc<str>,
    pub line: usize,
    pub column: usize,
}

impl Location {
    pub fn new(file: impl AsRef<str>, line: usize, column: usize) -> Self {
        Location::shared(Arc::from(file.as_ref()), line, column)
    }

    /// A location in `file`, shared with other locations (no copy of the name).
    pub fn shared(file: Arc<str>, line: usize, column: usize) -> Self {
        Location { file, line, column }
    }

    /// A location that names only a file (line and column unknown, printed as `file`).
    pub fn file_only(file: impl AsRef<str>) -> Self {
        Location::shared(Arc::from(file.as_ref()), 0, 0)
    }

    pub fn from_path(path: &Path, line: usize, column: usize) -> Self {
        Location::new(path.display().to_string(), line, column)
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let file = Escaped(&self.file, false);
        match (self.line, self.column) {
            (0, _) => write!(f, "{file}"),
            (l, 0) => write!(f, "{file}:{l}"),
            (l, c) => write!(f, "{file}:{l}:{c}"),
        }
    }
}

/// `s` with its control characters escaped (`\e`, `\u{9b}`, `\n`...), so that text
/// quoted from the input (a part type's name, a file name) cannot drive the terminal
/// it is printed on (clear the screen, set the window title, move the cursor).
pub fn escape(s: &str) -> String {
    Escaped(s, false).to_string()
}

/// [`escape`], keeping line breaks and tabs (for multi-line messages).
pub fn escape_lines(s: &str) -> String {
    Escaped(s, true).to_string()
}

fn needs_escape(c: char, keep_lines: bool) -> bool {
    match c {
        '\n' | '\t' => !keep_lines,
        // C0, DEL, C1 controls; the bidirectional overrides and isolates, which reorder
        // what the terminal shows
        c if c.is_control() => true,
        '\u{202a}'..='\u{202e}' | '\u{2066}'..='\u{2069}' => true,
        _ => false,
    }
}

/// Displays a string with its control characters escaped (see [`escape`]).
pub struct Escaped<'a>(pub &'a str, pub bool);

impl fmt::Display for Escaped<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let keep = self.1;
        if !self.0.chars().any(|c| needs_escape(c, keep)) {
            return f.write_str(self.0);
        }
        for c in self.0.chars() {
            if !needs_escape(c, keep) {
                write!(f, "{c}")?;
                continue;
            }
            match c {
                '\n' => f.write_str("\\n")?,
                '\t' => f.write_str("\\t")?,
                '\r' => f.write_str("\\r")?,
                '\u{1b}' => f.write_str("\\e")?,
                c => write!(f, "\\u{{{:x}}}", c as u32)?,
            }
        }
        Ok(())
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Severity {
    Error,
    Warning,
}

impl fmt::Display for Severity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Severity::Error => "error",
            Severity::Warning => "warning",
        })
    }
}

/// One problem found in the user's input: what is wrong, where, and what would fix it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Diagnostic {
    pub severity: Severity,
    /// A short stable kebab-case code, e.g. `unknown-part-type`; tests and tools match on it.
    pub code: &'static str,
    pub message: String,
    pub location: Option<Location>,
    /// What would fix it.
    pub hint: Option<String>,
}

impl Diagnostic {
    /// The stable JSON shape of a diagnostic (`check --json`, the server's `422`).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "severity": self.severity.to_string(),
            "code": self.code,
            "message": self.message,
            "file": self.location.as_ref().map(|l| &*l.file),
            "line": self.location.as_ref().and_then(|l| (l.line > 0).then_some(l.line)),
            "column": self.location.as_ref().and_then(|l| (l.column > 0).then_some(l.column)),
            "hint": self.hint,
        })
    }

    pub fn error(code: &'static str, message: impl Into<String>) -> Self {
        Diagnostic {
            severity: Severity::Error,
            code,
            message: message.into(),
            location: None,
            hint: None,
        }
    }

    pub fn warning(code: &'static str, message: impl Into<String>) -> Self {
        Diagnostic {
            severity: Severity::Warning,
            ..Diagnostic::error(code, message)
        }
    }

    pub fn at(mut self, location: Location) -> Self {
        self.location = Some(location);
        self
    }

    pub fn at_opt(mut self, location: Option<Location>) -> Self {
        self.location = location;
        self
    }

    pub fn hint(mut self, hint: impl Into<String>) -> Self {
        self.hint = Some(hint.into());
        self
    }

    pub fn is_error(&self) -> bool {
        self.severity == Severity::Error
    }
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(loc) = &self.location {
            write!(f, "{loc}: ")?;
        }
        // the message and hint quote the input: its control characters are escaped
        write!(
            f,
            "{}[{}]: {}",
            self.severity,
            self.code,
            Escaped(&self.message, true)
        )?;
        if let Some(h) = &self.hint {
            write!(f, "\n  hint: {}", Escaped(h, true))?;
        }
        Ok(())
    }
}

/// Sort diagnostics by file, line, column so that output is stable.
pub fn sort(diags: &mut [Diagnostic]) {
    diags.sort_by(|a, b| a.location.cmp(&b.location).then(a.code.cmp(b.code)));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_characters_are_escaped() {
        let d = Diagnostic::error(
            "unknown-part-type",
            "unknown part type `a\u{1b}[2Jb\u{9b}c`",
        )
        .at(Location::new("m\u{7}.yaml", 3, 4))
        .hint("line one\nline two\u{202e}");
        let s = d.to_string();
        assert!(!s.chars().any(|c| c.is_control() && c != '\n'), "{s:?}");
        assert!(s.contains("a\\e[2Jb\\u{9b}c"), "{s}");
        assert!(s.contains("m\\u{7}.yaml:3:4"), "{s}");
        assert!(s.contains("line one\n"), "{s}");
        assert!(s.contains("\\u{202e}"), "{s}");
        assert_eq!(escape("a\nb"), "a\\nb");
    }
}

/// `1 tick`, `2 ticks`: a count and its noun, singular for one (`word` + `s` else).
pub fn count(n: usize, word: &str) -> String {
    if n == 1 {
        format!("1 {word}")
    } else {
        format!("{n} {word}s")
    }
}

/// [`count`] for a noun whose plural is not `word` + `s` (`stratum`, `strata`).
pub fn count_as(n: usize, one: &str, many: &str) -> String {
    if n == 1 {
        format!("1 {one}")
    } else {
        format!("{n} {many}")
    }
}

#[cfg(test)]
mod count_tests {
    #[test]
    fn singular_for_one_only() {
        assert_eq!(super::count(1, "tick"), "1 tick");
        assert_eq!(super::count(0, "tick"), "0 ticks");
        assert_eq!(super::count(2, "node model"), "2 node models");
        assert_eq!(super::count_as(1, "stratum", "strata"), "1 stratum");
        assert_eq!(super::count_as(3, "stratum", "strata"), "3 strata");
    }
}
