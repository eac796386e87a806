//! The task planner's output and the behavior-tree synthesizer's input: a task network
//! (mission steps -> skills -> primitives) and the grounded primitive sequence.
//!
//! These types know nothing of RDF: every name is a plain string (part ids such as
//! `pB`, arms `left`/`right`, skill and primitive local names such as `pickUp`, `screw`).

use std::fmt;
use std::sync::Arc;

use litemap::LiteMap;
use nalgebra::Isometry3;

use crate::logic::{Arg, Atom, Clause, Cnf, Literal, Name, State};

/// A primitive's named parameters, ordered by name: a sorted vector, since a
/// primitive has a handful (a `BTreeMap` allocates a node of eleven slots for one, and
/// the parameters and poses were 40 % of a large plan's heap).
pub type Params = LiteMap<Name, Name>;

/// A primitive's named poses in the assembly frame, ordered by name (see [`Params`]).
pub type Poses = LiteMap<Name, Isometry3<f64>>;

/// A whole task plan for one mission.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskPlan {
    pub mission: String,
    /// One task per mission step, in execution order.
    pub tasks: Vec<Task>,
    /// The primitive sequence, in execution order; tasks refer to it by index.
    pub primitives: Vec<PlannedPrimitive>,
    /// The state the plan starts from.
    pub initial: State,
    /// What must hold at the end (every attachment done).
    pub goal: Vec<Atom>,
}

/// One mission step decomposed into skills.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    /// The mission step's index.
    pub step: usize,
    /// `place`, `attach` or `undo`.
    pub kind: String,
    /// Human-readable: `place pC on pD`, `attach a1+a2 (screw pB)`.
    pub label: String,
    /// The attachments the step makes (ids).
    pub attachments: Vec<String>,
    pub skills: Vec<SkillUse>,
}

/// One skill of a task, with the method that decomposed it.
#[derive(Debug, Clone, PartialEq)]
pub struct SkillUse {
    /// The skill's local name: `detect`, `pickUp`, `move`, `align`, `fasten`, `release`, `verify`.
    pub skill: String,
    /// The method's local name (`fastenByScrewing`), or the skill's default decomposition.
    pub method: String,
    /// Indices into [`TaskPlan::primitives`].
    pub primitives: Vec<usize>,
}

/// A grounded skill primitive `pa = (head, pre, post)` with its parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedPrimitive {
    pub index: usize,
    /// The task (mission step index) it belongs to.
    pub step: usize,
    /// The skill it belongs to (`fasten`).
    pub skill: Name,
    /// The primitive's local name (`screw`), the head of `pa`.
    pub name: Name,
    /// `left` or `right`.
    pub arm: Name,
    /// Named parameters: `part`, `target`, `arm`, `station`, `attachment`, ...
    pub params: Params,
    /// Named poses (`grasp`, `target`, `station`) in the assembly frame.
    pub poses: Poses,
    /// Its precondition, postcondition and effects ([`PlannedPrimitive::pre`] ...).
    pub formulas: Formulas,
    /// The named poses of `poses` it computes (its tree node writes them to the
    /// blackboard through output ports).
    pub computes: Vec<Name>,
}

impl PlannedPrimitive {
    /// Ground precondition, checked before the action.
    pub fn pre(&self) -> Cnf {
        self.formulas.pre()
    }

    /// Ground postcondition, checked after the action (the paper's extension).
    pub fn post(&self) -> Cnf {
        self.formulas.post()
    }

    /// The atoms the action adds.
    pub fn add(&self) -> Vec<Atom> {
        self.formulas.add()
    }

    /// The atoms the action deletes.
    pub fn del(&self) -> Vec<Atom> {
        self.formulas.del()
    }
}

/// A primitive's precondition, postcondition and effects, held as its operator's lifted
/// formulas (one copy per operator, shared) and the values of their variables, and
/// grounded when read.
///
/// Held ground, they were 40 % of a large plan's heap (at 10,000 parts, 80,000
/// primitives and 43 MB of literals and atoms); the values are a few names per
/// primitive. Grounding follows the planner's: a variable takes its value, an unbound
/// one stays a variable, and a clause or effect over `?attachment` when the motion
/// leaves it unbound holds once per attachment of the motion.
#[derive(Clone)]
pub struct Formulas {
    lifted: Arc<Lifted>,
    /// By variable of `lifted.vars`, its value.
    values: Box<[Option<Name>]>,
    /// The attachments `?attachment` ranges over (when it is unbound).
    atts: Box<[Name]>,
}

/// An operator's formulas over its variables.
#[derive(Debug, Clone, PartialEq)]
pub struct Lifted {
    pre: Cnf,
    post: Cnf,
    add: Vec<Literal>,
    del: Vec<Literal>,
    /// The variables the formulas mention (the order of [`Formulas`]' values).
    vars: Vec<Name>,
    /// The position of `?attachment` in `vars`.
    att: Option<usize>,
}

impl Lifted {
    /// Formulas over the variables `vars` (those they mention); `att` is the name of the
    /// variable that ranges over a motion's attachments.
    pub fn new(
        pre: Cnf,
        post: Cnf,
        add: Vec<Literal>,
        del: Vec<Literal>,
        vars: Vec<Name>,
        att: &str,
    ) -> Lifted {
        let att = vars.iter().position(|v| v == att);
        Lifted {
            pre,
            post,
            add,
            del,
            vars,
            att,
        }
    }
}

/// Whether `l` mentions the variable `var`.
fn mentions(l: &Literal, var: &str) -> bool {
    l.args.iter().any(|a| matches!(a, Arg::Var(v) if v == var))
}

impl Formulas {
    /// Formulas held ground (no variable has a value: a variable they mention stays one).
    pub fn ground(pre: Cnf, post: Cnf, add: Vec<Atom>, del: Vec<Atom>) -> Formulas {
        let lits = |atoms: Vec<Atom>| -> Vec<Literal> {
            atoms
                .into_iter()
                .map(|a| Literal {
                    negated: false,
                    name: a.name,
                    args: a.args.into_iter().map(Arg::Const).collect(),
                })
                .collect()
        };
        Formulas {
            lifted: Arc::new(Lifted {
                pre,
                post,
                add: lits(add),
                del: lits(del),
                vars: Vec::new(),
                att: None,
            }),
            values: Box::default(),
            atts: Box::default(),
        }
    }

    /// `lifted` with the value of each of its variables (`None`: unbound) and the
    /// attachments `?attachment` ranges over when it is unbound.
    pub fn lifted(lifted: Arc<Lifted>, values: Vec<Option<Name>>, atts: Vec<Name>) -> Formulas {
        debug_assert_eq!(values.len(), lifted.vars.len());
        let multi = lifted.att.is_some_and(|i| values[i].is_none());
        Formulas {
            values: values.into_boxed_slice(),
            atts: if multi {
                atts.into_boxed_slice()
            } else {
                Box::default()
            },
            lifted,
        }
    }

    /// Whether `?attachment` ranges over the attachments (a formula over it holds once
    /// per attachment).
    fn multi(&self) -> bool {
        self.lifted.att.is_some_and(|i| self.values[i].is_none())
    }

    fn att_var(&self) -> &str {
        self.lifted.att.map_or("", |i| &self.lifted.vars[i])
    }

    /// The value of an argument: a constant, `att` for `?attachment` when given, else
    /// the variable's value; `None` for an unbound variable.
    fn value<'s>(&'s self, a: &'s Arg, att: Option<&'s Name>) -> Option<&'s Name> {
        match a {
            Arg::Const(c) => Some(c),
            Arg::Var(v) => {
                if let Some(x) = att
                    && self.lifted.att.is_some_and(|i| self.lifted.vars[i] == *v)
                {
                    return Some(x);
                }
                let i = self.lifted.vars.iter().position(|x| x == v)?;
                self.values[i].as_ref()
            }
        }
    }

    fn literal(&self, l: &Literal, att: Option<&Name>) -> Literal {
        Literal {
            negated: l.negated,
            name: l.name.clone(),
            args: l
                .args
                .iter()
                .map(|a| match self.value(a, att) {
                    Some(c) => Arg::Const(c.clone()),
                    None => a.clone(),
                })
                .collect(),
        }
    }

    fn cnf(&self, cnf: &Cnf) -> Cnf {
        let multi = self.multi();
        let var = self.att_var();
        let mut out = Vec::with_capacity(cnf.0.len());
        for c in &cnf.0 {
            if multi && c.0.iter().any(|l| mentions(l, var)) {
                out.extend(
                    self.atts
                        .iter()
                        .map(|a| Clause(c.0.iter().map(|l| self.literal(l, Some(a))).collect())),
                );
            } else {
                out.push(Clause(c.0.iter().map(|l| self.literal(l, None)).collect()));
            }
        }
        Cnf(out)
    }

    fn atoms(&self, lits: &[Literal]) -> Vec<Atom> {
        let multi = self.multi();
        let var = self.att_var();
        let atom = |l: &Literal, att: Option<&Name>| Atom {
            name: l.name.clone(),
            args: l
                .args
                .iter()
                .map(|a| match self.value(a, att) {
                    Some(c) => c.clone(),
                    // an effect is ground (the planner applies no other); a variable
                    // left by a caller's template reads as itself
                    None => match a {
                        Arg::Var(v) | Arg::Const(v) => smol_str::format_smolstr!("?{v}"),
                    },
                })
                .collect(),
        };
        let mut out = Vec::with_capacity(lits.len());
        for l in lits {
            if multi && mentions(l, var) {
                out.extend(self.atts.iter().map(|a| atom(l, Some(a))));
            } else {
                out.push(atom(l, None));
            }
        }
        out
    }

    /// The ground precondition.
    pub fn pre(&self) -> Cnf {
        self.cnf(&self.lifted.pre)
    }

    /// The ground postcondition.
    pub fn post(&self) -> Cnf {
        self.cnf(&self.lifted.post)
    }

    /// The ground add effects.
    pub fn add(&self) -> Vec<Atom> {
        self.atoms(&self.lifted.add)
    }

    /// The ground delete effects.
    pub fn del(&self) -> Vec<Atom> {
        self.atoms(&self.lifted.del)
    }
}

/// Equal when they ground to the same formulas (however they are held).
impl PartialEq for Formulas {
    fn eq(&self, o: &Formulas) -> bool {
        (Arc::ptr_eq(&self.lifted, &o.lifted) && self.values == o.values && self.atts == o.atts)
            || (self.pre() == o.pre()
                && self.post() == o.post()
                && self.add() == o.add()
                && self.del() == o.del())
    }
}

impl fmt::Debug for Formulas {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Formulas")
            .field("pre", &self.pre())
            .field("post", &self.post())
            .field("add", &self.add())
            .field("del", &self.del())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::logic::parse_cnf;

    fn lits(text: &str) -> Vec<Literal> {
        parse_cnf([text]).unwrap().0.remove(0).0
    }

    fn lifted() -> Arc<Lifted> {
        Arc::new(Lifted::new(
            parse_cnf(["attached(?attachment) | free(?arm)", "holding(?part, ?arm)"]).unwrap(),
            parse_cnf(["seated(?part, ?hole)"]).unwrap(),
            lits("attached(?attachment) | ready(?part)"),
            lits("holding(?part, ?arm)"),
            ["arm", "attachment", "hole", "part"]
                .map(Name::from)
                .to_vec(),
            "attachment",
        ))
    }

    fn names(xs: &[&str]) -> Vec<Name> {
        xs.iter().map(|&x| Name::from(x)).collect()
    }

    fn text(c: &Cnf) -> Vec<String> {
        c.0.iter().map(ToString::to_string).collect()
    }

    /// An unbound `?attachment` ranges over the motion's attachments (one clause, one
    /// effect per attachment); another unbound variable stays a variable.
    #[test]
    fn unbound_attachment_ranges_over_the_attachments() {
        let values = vec![Some("left".into()), None, None, Some("pB".into())];
        let f = Formulas::lifted(lifted(), values, names(&["a1", "a2"]));
        assert_eq!(
            text(&f.pre()),
            [
                "attached(a1) | free(left)",
                "attached(a2) | free(left)",
                "holding(pB, left)"
            ]
        );
        assert_eq!(text(&f.post()), ["seated(pB, ?hole)"]);
        let add: Vec<String> = f.add().iter().map(ToString::to_string).collect();
        assert_eq!(add, ["attached(a1)", "attached(a2)", "ready(pB)"]);
        let del: Vec<String> = f.del().iter().map(ToString::to_string).collect();
        assert_eq!(del, ["holding(pB, left)"]);
    }

    /// A bound `?attachment` is one value; the attachments given are then not kept.
    #[test]
    fn bound_attachment_is_one_value() {
        let values = vec![
            Some("left".into()),
            Some("a7".into()),
            None,
            Some("pB".into()),
        ];
        let f = Formulas::lifted(lifted(), values, names(&["a1", "a2"]));
        assert_eq!(
            text(&f.pre()),
            ["attached(a7) | free(left)", "holding(pB, left)"]
        );
        assert!(f.atts.is_empty());
        let add: Vec<String> = f.add().iter().map(ToString::to_string).collect();
        assert_eq!(add, ["attached(a7)", "ready(pB)"]);
    }

    /// With no attachment to range over, what mentions `?attachment` holds for none.
    #[test]
    fn no_attachments_leave_no_attachment_clause() {
        let values = vec![Some("left".into()), None, None, Some("pB".into())];
        let f = Formulas::lifted(lifted(), values, Vec::new());
        assert_eq!(text(&f.pre()), ["holding(pB, left)"]);
        let add: Vec<String> = f.add().iter().map(ToString::to_string).collect();
        assert_eq!(add, ["ready(pB)"]);
    }

    /// Formulas are equal when they ground alike, lifted or held ground; not otherwise.
    #[test]
    fn equality_is_by_the_ground_formulas() {
        let values = vec![
            Some("left".into()),
            Some("a7".into()),
            Some("h1".into()),
            Some("pB".into()),
        ];
        let l = Formulas::lifted(lifted(), values.clone(), Vec::new());
        let g = Formulas::ground(l.pre(), l.post(), l.add(), l.del());
        assert_eq!(l, g);
        assert_eq!(g, l);
        let mut other = values;
        other[3] = Some("pC".into());
        let m = Formulas::lifted(lifted(), other, Vec::new());
        assert_ne!(l, m);
        assert_ne!(g, m);
    }
}
