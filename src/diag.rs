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
        match (self.line, self.column) {
            (0, _) => write!(f, "{}", self.file),
            (l, 0) => write!(f, "{}:{}", self.file, l),
            (l, c) => write!(f, "{}:{}:{}", self.file, l, c),
        }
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
        write!(f, "{}[{}]: {}", self.severity, self.code, self.message)?;
        if let Some(h) = &self.hint {
            write!(f, "\n  hint: {h}")?;
        }
        Ok(())
    }
}

/// Sort diagnostics by file, line, column so that output is stable.
pub fn sort(diags: &mut [Diagnostic]) {
    diags.sort_by(|a, b| a.location.cmp(&b.location).then(a.code.cmp(b.code)));
}
