//! The journal file of `run --journal` / `--resume`: who may write it, which run it
//! belongs to, and where a resumed run and its journal part ways.
//!
//! - **One writer.** The journal is opened without truncating it and locked with an
//!   OS file lock (`File::try_lock`, flock on Unix) before anything else happens; a
//!   second run on the same file is refused with the lock file's path (flock cannot
//!   name its holder). The kernel drops the lock when its process dies, so a run
//!   killed with SIGKILL never blocks its resume.
//! - **No silent truncation.** `--journal J` on a non-empty J is refused unless
//!   `--overwrite` (use `--resume J` to continue it).
//! - **Identity.** The first line, `{"journal": 2, "identity": HEX, "inputs": {...}}`,
//!   holds a SHA-256 digest of the mission's bytes, the KB and rule files' bytes and
//!   the run's options; a resume with another identity is refused naming what differs
//!   when it can.
//! - **Sequence.** Every later line carries `"seq"`, 1, 2, ... in order; a gap, a
//!   repeat or a line that is not an entry is refused with its line. While replaying,
//!   each primitive and attachment record must be the one the resumed run does next
//!   (its plan step: the primitive, its ports with the attachment, its effects), and a
//!   journal with entries past the end of the run is refused: each with the line and
//!   what the run expected there.

use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use serde_json::{Value, json};
use sha2::{Digest, Sha256};

use super::engine::JournalEntry;

/// The journal format written: 2 (a header line, and `seq` in every entry).
pub const FORMAT: u64 = 2;

/// The most bytes of a journal read on resume (a 100,000-part run journals about
/// 100 MB).
pub const MAX_JOURNAL_BYTES: u64 = 4 << 30;

/// What identifies a run: the digest and the inputs it was made from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Identity {
    /// Hex SHA-256 of the inputs (see [`Identity::new`]).
    pub digest: String,
    /// `name -> digest` of each input, to say which differs.
    pub inputs: Vec<(String, String)>,
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

impl Identity {
    /// The identity of a run over `inputs`: `(name, bytes)` pairs (the mission file,
    /// each KB and rule file, the options rendered as text), in a fixed order.
    pub fn new(inputs: &[(String, Vec<u8>)]) -> Identity {
        let mut all = Sha256::new();
        let mut named = Vec::new();
        for (name, bytes) in inputs {
            let d = hex(&Sha256::digest(bytes));
            all.update((name.len() as u64).to_le_bytes());
            all.update(name.as_bytes());
            all.update(d.as_bytes());
            named.push((name.clone(), d));
        }
        Identity {
            digest: hex(&all.finalize()),
            inputs: named,
        }
    }

    fn header(&self) -> String {
        let inputs: serde_json::Map<String, Value> = self
            .inputs
            .iter()
            .map(|(k, v)| (k.clone(), Value::String(v.clone())))
            .collect();
        json!({"journal": FORMAT, "identity": self.digest, "inputs": inputs}).to_string()
    }
}

/// A journal open for writing: locked, its header written, appending entries with
/// their sequence numbers, each synced before the next.
pub struct Journal {
    file: File,
    path: PathBuf,
    /// Entries appended by this run.
    pub written: usize,
    /// The `seq` of the next entry.
    next_seq: usize,
    /// The line of each entry read for replay, by index.
    lines: Vec<usize>,
    /// The line after the last one read.
    end_line: usize,
}

impl Journal {
    /// Appends `e` (synced).
    pub fn append(&mut self, e: &JournalEntry) -> Result<(), String> {
        let mut v: Value = serde_json::from_str(&e.to_line()).unwrap_or(Value::Null);
        if let Value::Object(m) = &mut v {
            m.insert("seq".into(), json!(self.next_seq));
        }
        let mut line = v.to_string();
        line.push('\n');
        self.file
            .write_all(line.as_bytes())
            .and_then(|_| self.file.sync_data())
            .map_err(|e| format!("journal write: {e}"))?;
        self.written += 1;
        self.next_seq += 1;
        Ok(())
    }

    /// The line of the replay entry that has `remaining` entries from it to the end
    /// (itself included), or the end of the journal when `remaining` is 0.
    fn line_of(&self, remaining: usize) -> usize {
        let i = self.lines.len().saturating_sub(remaining);
        self.lines.get(i).copied().unwrap_or(self.end_line)
    }

    /// The message of a replayed entry that is not what the run does: `found` is the
    /// journal's entry (which had `remaining` entries from it to the end), `expected`
    /// what the run did.
    pub fn mismatch(
        &self,
        remaining: usize,
        found: Option<&JournalEntry>,
        expected: &JournalEntry,
    ) -> String {
        format!(
            "journal {}:{}: {}, but this run does {} there: the mission, KB or faults differ, or the journal was edited",
            self.path.display(),
            self.line_of(remaining),
            match found {
                Some(f) => format!("the journal has {}", describe(f)),
                None => "the journal ends".into(),
            },
            describe(expected)
        )
    }

    /// The message of a primitive's attachment that the journal does not record after
    /// it (`found`, with `remaining` entries from it, is what it has instead).
    pub fn missing_attachment(
        &self,
        remaining: usize,
        found: Option<&JournalEntry>,
        attachment: &str,
    ) -> String {
        self.mismatch(
            remaining,
            found,
            &JournalEntry::Attachment(attachment.to_string()),
        )
    }

    /// The message of a journal with `remaining` entries left when the run ended.
    pub fn past_the_end(&self, remaining: usize) -> String {
        format!(
            "journal {}:{}: {remaining} entr{} past the end of this run (it finished after line {}): the journal is not this run's, or was edited",
            self.path.display(),
            self.line_of(remaining),
            if remaining == 1 { "y" } else { "ies" },
            self.line_of(remaining).saturating_sub(1)
        )
    }
}

fn describe(e: &JournalEntry) -> String {
    match e {
        JournalEntry::Attachment(a) => format!("the attachment record of `{a}`"),
        JournalEntry::Primitive { id, ports, .. } => {
            let step = ports
                .iter()
                .find(|(k, _)| k == "attachment")
                .map(|(_, v)| format!(" of attachment `{v}`"))
                .unwrap_or_default();
            format!("primitive `{id}`{step}")
        }
    }
}

/// Why a journal cannot be opened: the CLI's exit code follows `user`.
#[derive(Debug)]
pub struct OpenError {
    pub message: String,
    pub hint: Option<String>,
    /// The user's doing (exit 1), not an I/O failure (exit 4).
    pub user: bool,
}

impl OpenError {
    fn user(message: String, hint: &str) -> OpenError {
        OpenError {
            message,
            hint: Some(hint.to_string()),
            user: true,
        }
    }
}

impl std::fmt::Display for OpenError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)?;
        if let Some(h) = &self.hint {
            write!(f, " ({h})")?;
        }
        Ok(())
    }
}

/// How to open a journal.
#[derive(Debug, Clone, Default)]
pub struct JournalOpen {
    /// Replay the existing journal, then append.
    pub resume: bool,
    /// Start a new journal over a non-empty one.
    pub overwrite: bool,
    /// The run's identity; `None` neither writes nor checks one (the header says null).
    pub identity: Option<Identity>,
}

/// Opens, locks and (when resuming) reads and checks the journal at `path`: the
/// journal to append to, and the entries to replay.
pub fn open(path: &Path, o: &JournalOpen) -> Result<(Journal, Vec<JournalEntry>), OpenError> {
    let shown = path.display();
    let io = |what: &str, e: std::io::Error| OpenError {
        message: format!("cannot {what} journal {shown}: {e}"),
        hint: None,
        user: matches!(
            e.kind(),
            std::io::ErrorKind::NotFound
                | std::io::ErrorKind::PermissionDenied
                | std::io::ErrorKind::IsADirectory
        ),
    };
    if let Ok(m) = std::fs::metadata(path)
        && !m.is_file()
    {
        return Err(OpenError::user(
            format!("journal {shown} is not a regular file"),
            "give --journal the path of a regular file (it is appended to and synced)",
        ));
    }
    let mut file = OpenOptions::new()
        .read(true)
        .append(true)
        .create(!o.resume)
        .open(path)
        .map_err(|e| io("open", e))?;
    match file.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            return Err(OpenError::user(
                format!(
                    "journal {shown} is locked by another asmkb run (lock file: {shown}; the lock does not name its holder)"
                ),
                "wait for that run to end, or give another --journal file; a run killed by a crash releases the lock",
            ));
        }
        Err(std::fs::TryLockError::Error(e)) => return Err(io("lock", e)),
    }
    let len = file.metadata().map_err(|e| io("read", e))?.len();
    if !o.resume {
        if len > 0 && !o.overwrite {
            return Err(OpenError::user(
                format!("journal {shown} already exists and is not empty ({len} bytes)"),
                "continue it with --resume FILE, or start it anew with --overwrite",
            ));
        }
        file.set_len(0).map_err(|e| io("truncate", e))?;
        let mut j = Journal {
            file,
            path: path.to_path_buf(),
            written: 0,
            next_seq: 1,
            lines: Vec::new(),
            end_line: 2,
        };
        let header = match &o.identity {
            Some(id) => id.header(),
            None => json!({"journal": FORMAT, "identity": null}).to_string(),
        };
        j.file
            .write_all(format!("{header}\n").as_bytes())
            .and_then(|_| j.file.sync_data())
            .map_err(|e| io("write", e))?;
        // make the new file's directory entry durable too
        let dir = path
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
        return Ok((j, Vec::new()));
    }
    if len > MAX_JOURNAL_BYTES {
        return Err(OpenError::user(
            format!("journal {shown} is {len} bytes, more than the limit of {MAX_JOURNAL_BYTES}"),
            "this is not a journal asmkb wrote",
        ));
    }
    let mut bytes = Vec::new();
    (&file)
        .take(MAX_JOURNAL_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| io("read", e))?;
    // a torn last line (a crash mid-write) is cut off, so appending starts afresh
    if !bytes.is_empty() && !bytes.ends_with(b"\n") {
        let keep = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
        file.set_len(keep as u64)
            .and_then(|_| file.sync_all())
            .map_err(|e| io("repair", e))?;
        bytes.truncate(keep);
    }
    if bytes.is_empty() {
        // killed before its header was written: the journal starts here
        let header = match &o.identity {
            Some(id) => id.header(),
            None => json!({"journal": FORMAT, "identity": null}).to_string(),
        };
        file.write_all(format!("{header}\n").as_bytes())
            .and_then(|_| file.sync_data())
            .map_err(|e| io("write", e))?;
        bytes = format!("{header}\n").into_bytes();
    }
    let parsed = parse(path, &bytes)?;
    if let (Some(want), Some(have)) = (&o.identity, &parsed.identity)
        && want.digest != have.digest
    {
        let differ: Vec<&str> = want
            .inputs
            .iter()
            .filter(|(k, v)| {
                have.inputs
                    .iter()
                    .find(|(hk, _)| hk == k)
                    .is_none_or(|(_, hv)| hv != v)
            })
            .map(|(k, _)| k.as_str())
            .chain(
                have.inputs
                    .iter()
                    .filter(|(k, _)| !want.inputs.iter().any(|(wk, _)| wk == k))
                    .map(|(k, _)| k.as_str()),
            )
            .collect();
        return Err(OpenError::user(
            format!(
                "journal {shown}:1: the journal is of another run (identity {}, this run's {}){}",
                short(&have.digest),
                short(&want.digest),
                if differ.is_empty() {
                    String::new()
                } else {
                    format!("; what differs: {}", differ.join(", "))
                }
            ),
            "resume with the mission, KB, rules and options of the run that wrote it, or start anew with --journal FILE --overwrite",
        ));
    }
    let (lines, entries): (Vec<usize>, Vec<JournalEntry>) = parsed.entries.into_iter().unzip();
    let n = entries.len();
    Ok((
        Journal {
            file,
            path: path.to_path_buf(),
            written: 0,
            next_seq: n + 1,
            lines,
            end_line: parsed.end_line,
        },
        entries,
    ))
}

fn short(d: &str) -> &str {
    &d[..d.len().min(12)]
}

/// A journal's contents.
#[derive(Debug)]
pub struct Parsed {
    /// The header's identity (`None`: the header says null, or a format-1 journal).
    pub identity: Option<Identity>,
    /// Each entry with its line.
    pub entries: Vec<(usize, JournalEntry)>,
    /// The line after the last.
    pub end_line: usize,
}

/// Parses a journal's bytes (a torn last line, not ended by a line break, is dropped):
/// the header, then entries numbered 1, 2, ... A journal without a header (format 1)
/// is read with its entries unnumbered.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<Parsed, OpenError> {
    let shown = path.display();
    let bad = |line: usize, what: String| {
        OpenError::user(
            format!("journal {shown}:{line}: {what}"),
            "a journal is written by asmkb run --journal; start anew with --journal FILE --overwrite",
        )
    };
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1;
        bad(line, "not valid UTF-8".into())
    })?;
    let torn = !text.is_empty() && !text.ends_with('\n');
    let all: Vec<&str> = text.lines().collect();
    let mut out = Parsed {
        identity: None,
        entries: Vec::new(),
        end_line: all.len() + 1,
    };
    let mut numbered = false;
    for (i, l) in all.iter().enumerate() {
        let line = i + 1;
        if l.trim().is_empty() {
            continue;
        }
        let v: Option<Value> = serde_json::from_str(l).ok();
        if line == 1
            && let Some(h) = v.as_ref().and_then(|v| v.get("journal"))
        {
            if h.as_u64() != Some(FORMAT) {
                return Err(bad(
                    line,
                    format!("journal format {h}, this asmkb reads {FORMAT}"),
                ));
            }
            let v = v.as_ref().expect("parsed");
            out.identity = v.get("identity").and_then(Value::as_str).map(|d| Identity {
                digest: d.to_string(),
                inputs: v
                    .get("inputs")
                    .and_then(Value::as_object)
                    .map(|m| {
                        m.iter()
                            .map(|(k, v)| (k.clone(), v.as_str().unwrap_or("").to_string()))
                            .collect()
                    })
                    .unwrap_or_default(),
            });
            numbered = true;
            continue;
        }
        let entry = JournalEntry::parse(l);
        match entry {
            Some(e) => {
                if numbered {
                    let want = out.entries.len() + 1;
                    match v
                        .as_ref()
                        .and_then(|v| v.get("seq"))
                        .and_then(Value::as_u64)
                    {
                        Some(s) if s as usize == want => {}
                        Some(s) => {
                            return Err(bad(
                                line,
                                format!(
                                    "entry number {s} where entry {want} was expected (an entry lost, repeated or moved)"
                                ),
                            ));
                        }
                        None => {
                            return Err(bad(line, format!("entry {want} has no sequence number")));
                        }
                    }
                }
                out.entries.push((line, e));
            }
            None if torn && line == all.len() => {
                out.end_line = line;
                break;
            }
            None => return Err(bad(line, "not a journal entry".into())),
        }
    }
    Ok(out)
}

/// Reads a journal's entries (bounded; a torn last line dropped).
pub fn read(path: &Path) -> Result<Parsed, String> {
    let bytes = crate::fsio::read_bounded(path, MAX_JOURNAL_BYTES).map_err(|e| match e {
        crate::fsio::ReadError::Io(e) => format!("cannot read journal {}: {e}", path.display()),
        crate::fsio::ReadError::TooLarge { .. } => format!(
            "journal {} is more than {MAX_JOURNAL_BYTES} bytes",
            path.display()
        ),
    })?;
    parse(path, &bytes).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prim(id: &str) -> JournalEntry {
        JournalEntry::Primitive {
            id: id.into(),
            ports: vec![("attachment".into(), "a1".into())],
            add: Vec::new(),
            del: Vec::new(),
        }
    }

    #[test]
    fn lock_overwrite_identity_and_sequence() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("j");
        let id = Identity::new(&[("mission".into(), b"m".to_vec())]);
        let o = JournalOpen {
            identity: Some(id.clone()),
            ..Default::default()
        };
        let (mut j, _) = open(&p, &o).unwrap();
        j.append(&prim("Pick")).unwrap();
        j.append(&JournalEntry::Attachment("a1".into())).unwrap();
        // a second writer is refused while the first holds the lock
        let e = open(
            &p,
            &JournalOpen {
                resume: true,
                ..o.clone()
            },
        )
        .err()
        .unwrap();
        assert!(e.message.contains("locked"), "{e}");
        drop(j);
        // an existing journal is not truncated without --overwrite
        let e = open(&p, &o).err().unwrap();
        assert!(
            e.user && e.hint.as_deref().unwrap().contains("--resume"),
            "{e}"
        );
        let (j, entries) = open(
            &p,
            &JournalOpen {
                resume: true,
                ..o.clone()
            },
        )
        .unwrap();
        assert_eq!(entries.len(), 2);
        assert_eq!(j.line_of(2), 2);
        assert_eq!(j.line_of(0), 4);
        drop(j);
        // another run's identity
        let other = Identity::new(&[("mission".into(), b"n".to_vec())]);
        let e = open(
            &p,
            &JournalOpen {
                resume: true,
                identity: Some(other),
                ..Default::default()
            },
        )
        .err()
        .unwrap();
        assert!(
            e.message.contains(":1:") && e.message.contains("mission"),
            "{e}"
        );
        // a lost line is found by its sequence number
        let text = std::fs::read_to_string(&p).unwrap();
        let cut: Vec<&str> = text.lines().collect();
        std::fs::write(&p, format!("{}\n{}\n", cut[0], cut[2])).unwrap();
        let e = open(&p, &JournalOpen { resume: true, ..o }).err().unwrap();
        assert!(
            e.message.contains(":2: entry number 2 where entry 1"),
            "{e}"
        );
    }
}
