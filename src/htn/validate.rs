//! The plan validator: replays the primitive sequence from the plan's initial state
//! (over interned atoms: a hash set of symbol ids).

use thiserror::Error;

use std::collections::HashSet;

use super::intern::{FxBuild, FxHashMap, Key, KeyBuf};
use super::plan::TaskPlan;
use crate::diag::Diagnostic;
use crate::logic::{Arg, Atom, Cnf, Literal, Name};

/// What the replay found false.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ValidationError {
    #[error("primitive {index} `{name}`: precondition `{clause}` is false before it")]
    Precondition {
        index: usize,
        name: String,
        clause: String,
    },
    #[error("primitive {index} `{name}`: postcondition `{clause}` is false after it")]
    Postcondition {
        index: usize,
        name: String,
        clause: String,
    },
    #[error("primitive {index} `{name}`: condition `{clause}` is not ground")]
    NotGround {
        index: usize,
        name: String,
        clause: String,
    },
    #[error("the goal `{atom}` does not hold at the end of the plan")]
    Goal { atom: String },
}

impl From<&ValidationError> for Diagnostic {
    fn from(e: &ValidationError) -> Diagnostic {
        Diagnostic::error("invalid-task-plan", e.to_string())
            .hint("the primitive sequence was changed, or a primitive's effects do not give the next one's precondition")
    }
}

/// Symbols numbered as met (membership only), owned: the plan grounds its effects
/// when they are read.
#[derive(Default)]
struct Syms {
    ids: FxHashMap<Name, u32>,
}

impl Syms {
    fn intern(&mut self, x: &Name) -> u32 {
        if let Some(&i) = self.ids.get(x.as_str()) {
            return i;
        }
        let i = self.ids.len() as u32;
        self.ids.insert(x.clone(), i);
        i
    }

    fn id(&self, x: &str) -> Option<u32> {
        self.ids.get(x).copied()
    }
}

/// The replayed state: interned atoms.
struct Replay {
    syms: Syms,
    state: HashSet<Key, FxBuild>,
}

impl Replay {
    fn key(&mut self, a: &Atom) -> Key {
        let mut k = KeyBuf::new(a.args.len() + 1);
        let s = k.slice_mut();
        s[0] = self.syms.intern(&a.name);
        for (x, v) in s[1..].iter_mut().zip(&a.args) {
            *x = self.syms.intern(v);
        }
        Key::new(k.slice())
    }

    fn holds(&self, a: &Atom) -> bool {
        let mut k = KeyBuf::new(a.args.len() + 1);
        let s = k.slice_mut();
        let Some(n) = self.syms.id(&a.name) else {
            return false;
        };
        s[0] = n;
        for (x, v) in s[1..].iter_mut().zip(&a.args) {
            let Some(v) = self.syms.id(v) else {
                return false;
            };
            *x = v;
        }
        self.state.contains(k.slice())
    }

    /// Whether a ground literal holds (negation as absence); `None` if not ground.
    fn literal(&self, l: &Literal) -> Option<bool> {
        let mut k = KeyBuf::new(l.args.len() + 1);
        let s = k.slice_mut();
        let mut known = true;
        for (x, a) in s[1..].iter_mut().zip(&l.args) {
            match a {
                Arg::Const(c) => match self.syms.id(c) {
                    Some(v) => *x = v,
                    None => known = false,
                },
                Arg::Var(_) => return None,
            }
        }
        match self.syms.id(&l.name) {
            Some(n) if known => {
                s[0] = n;
                Some(self.state.contains(k.slice()) != l.negated)
            }
            // a symbol no atom of the state has
            _ => Some(l.negated),
        }
    }

    /// The first clause of a ground CNF that is false (or not ground).
    fn check(&self, cnf: &Cnf) -> Option<(String, bool)> {
        for c in &cnf.0 {
            let mut any = false;
            for l in &c.0 {
                match self.literal(l) {
                    Some(true) => {
                        any = true;
                        break;
                    }
                    Some(false) => {}
                    None => return Some((c.to_string(), false)),
                }
            }
            if !any {
                return Some((c.to_string(), true));
            }
        }
        None
    }
}

/// Replays `plan.primitives` from `plan.initial`: every precondition before its
/// primitive, every postcondition after it (delete effects, then add effects applied),
/// and the goal at the end.
pub fn validate(plan: &TaskPlan) -> Result<(), ValidationError> {
    let mut r = Replay {
        syms: Syms::default(),
        state: HashSet::with_capacity_and_hasher(plan.initial.0.len(), FxBuild::default()),
    };
    for a in &plan.initial.0 {
        let k = r.key(a);
        r.state.insert(k);
    }
    for (i, p) in plan.primitives.iter().enumerate() {
        if let Some((clause, ground)) = r.check(&p.pre()) {
            return Err(if ground {
                ValidationError::Precondition {
                    index: i,
                    name: p.name.to_string(),
                    clause,
                }
            } else {
                ValidationError::NotGround {
                    index: i,
                    name: p.name.to_string(),
                    clause,
                }
            });
        }
        for a in &p.del() {
            if r.holds(a) {
                let k = r.key(a);
                r.state.remove(&k);
            }
        }
        for a in &p.add() {
            let k = r.key(a);
            r.state.insert(k);
        }
        if let Some((clause, ground)) = r.check(&p.post()) {
            return Err(if ground {
                ValidationError::Postcondition {
                    index: i,
                    name: p.name.to_string(),
                    clause,
                }
            } else {
                ValidationError::NotGround {
                    index: i,
                    name: p.name.to_string(),
                    clause,
                }
            });
        }
    }
    match plan.goal.iter().find(|a| !r.holds(a)) {
        Some(a) => Err(ValidationError::Goal {
            atom: a.to_string(),
        }),
        None => Ok(()),
    }
}
