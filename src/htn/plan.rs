//! The task planner's output and the behavior-tree synthesizer's input: a task network
//! (mission steps -> skills -> primitives) and the grounded primitive sequence.
//!
//! These types know nothing of RDF: every name is a plain string (part ids such as
//! `pB`, arms `left`/`right`, skill and primitive local names such as `pickUp`, `screw`).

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
#[derive(Debug, Clone)]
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
    /// Named parameters: `part`, `target`, `arm`, `station`, `attachment`, ... A
    /// planned primitive's formulas read their variables' values here (see
    /// [`Formulas`]).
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
        self.formulas.pre(&self.params)
    }

    /// Ground postcondition, checked after the action (the paper's extension).
    pub fn post(&self) -> Cnf {
        self.formulas.post(&self.params)
    }

    /// The atoms the action adds.
    pub fn add(&self) -> Vec<Atom> {
        self.formulas.add(&self.params)
    }

    /// The atoms the action deletes.
    pub fn del(&self) -> Vec<Atom> {
        self.formulas.del(&self.params)
    }
}

/// Equal when every field is, the formulas compared ground (however they are held).
impl PartialEq for PlannedPrimitive {
    fn eq(&self, o: &PlannedPrimitive) -> bool {
        self.index == o.index
            && self.step == o.step
            && self.skill == o.skill
            && self.name == o.name
            && self.arm == o.arm
            && self.params == o.params
            && self.poses == o.poses
            && self.computes == o.computes
            && (self.formulas.same(&o.formulas)
                || (self.pre() == o.pre()
                    && self.post() == o.post()
                    && self.add() == o.add()
                    && self.del() == o.del()))
    }
}

/// A primitive's precondition, postcondition and effects, held as its operator's lifted
/// formulas (one copy per operator, shared) and the values of their variables, and
/// grounded when read.
///
/// Held ground, they were 40 % of a large plan's heap (at 10,000 parts, 80,000
/// primitives and 43 MB of literals and atoms). The values are the primitive's
/// parameters of the variables' names, except where the planner gave a parameter
/// another value than the variable's (then they are held here). Grounding follows the
/// planner's: a variable takes its value, an unbound one stays a variable, and a
/// clause or effect over `?attachment` when the motion leaves it unbound holds once
/// per attachment of the motion.
#[derive(Debug, Clone)]
pub struct Formulas {
    lifted: Arc<Lifted>,
    /// By variable of `lifted.vars`, its value; `None`: the parameters give them.
    values: Option<Box<[Option<Name>]>>,
    /// The attachments `?attachment` ranges over (when it is unbound).
    atts: Box<[Name]>,
    /// `?attachment` is one of the variables, and unbound.
    multi: bool,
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
            values: Some(Box::default()),
            atts: Box::default(),
            multi: false,
        }
    }

    /// `lifted` with the value of each of its variables (`None`: unbound) and the
    /// attachments `?attachment` ranges over when it is unbound, for a primitive of the
    /// parameters `params` (the values are not held where the parameters give them).
    pub fn lifted(
        lifted: Arc<Lifted>,
        values: Vec<Option<Name>>,
        atts: impl IntoIterator<Item = Name>,
        params: &Params,
    ) -> Formulas {
        debug_assert_eq!(values.len(), lifted.vars.len());
        let multi = lifted.att.is_some_and(|i| values[i].is_none());
        let mut me = Formulas {
            values: None,
            // made only when `?attachment` ranges over them
            atts: if multi {
                atts.into_iter().collect()
            } else {
                Box::default()
            },
            multi,
            lifted,
        };
        if (0..values.len()).any(|i| me.param_value(i, params) != values[i].as_ref()) {
            me.values = Some(values.into_boxed_slice());
        }
        me
    }

    /// Whether `self` and `o` are held alike (then they ground alike).
    pub fn same(&self, o: &Formulas) -> bool {
        Arc::ptr_eq(&self.lifted, &o.lifted)
            && self.values == o.values
            && self.atts == o.atts
            && self.multi == o.multi
    }

    /// The value the parameters give variable `i`: none for `?attachment` when it
    /// ranges over the attachments.
    fn param_value<'p>(&self, i: usize, params: &'p Params) -> Option<&'p Name> {
        if self.multi && self.lifted.att == Some(i) {
            return None;
        }
        params.get(self.lifted.vars[i].as_str())
    }

    fn att_var(&self) -> &str {
        self.lifted.att.map_or("", |i| &self.lifted.vars[i])
    }

    /// The value of an argument: a constant, `att` for `?attachment` when given, else
    /// the variable's value; `None` for an unbound variable.
    fn value<'s>(
        &'s self,
        a: &'s Arg,
        att: Option<&'s Name>,
        params: &'s Params,
    ) -> Option<&'s Name> {
        match a {
            Arg::Const(c) => Some(c),
            Arg::Var(v) => {
                if let Some(x) = att
                    && self.lifted.att.is_some_and(|i| self.lifted.vars[i] == *v)
                {
                    return Some(x);
                }
                let i = self.lifted.vars.iter().position(|x| x == v)?;
                match &self.values {
                    Some(values) => values[i].as_ref(),
                    None => self.param_value(i, params),
                }
            }
        }
    }

    fn literal(&self, l: &Literal, att: Option<&Name>, params: &Params) -> Literal {
        Literal {
            negated: l.negated,
            name: l.name.clone(),
            args: l
                .args
                .iter()
                .map(|a| match self.value(a, att, params) {
                    Some(c) => Arg::Const(c.clone()),
                    None => a.clone(),
                })
                .collect(),
        }
    }

    fn cnf(&self, cnf: &Cnf, params: &Params) -> Cnf {
        let var = self.att_var();
        let mut out = Vec::with_capacity(cnf.0.len());
        for c in &cnf.0 {
            if self.multi && c.0.iter().any(|l| mentions(l, var)) {
                out.extend(self.atts.iter().map(|a| {
                    Clause(
                        c.0.iter()
                            .map(|l| self.literal(l, Some(a), params))
                            .collect(),
                    )
                }));
            } else {
                out.push(Clause(
                    c.0.iter().map(|l| self.literal(l, None, params)).collect(),
                ));
            }
        }
        Cnf(out)
    }

    fn atoms(&self, lits: &[Literal], params: &Params) -> Vec<Atom> {
        let var = self.att_var();
        let atom = |l: &Literal, att: Option<&Name>| Atom {
            name: l.name.clone(),
            args: l
                .args
                .iter()
                .map(|a| match self.value(a, att, params) {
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
            if self.multi && mentions(l, var) {
                out.extend(self.atts.iter().map(|a| atom(l, Some(a))));
            } else {
                out.push(atom(l, None));
            }
        }
        out
    }

    /// The ground precondition, for a primitive of the parameters `params`.
    pub fn pre(&self, params: &Params) -> Cnf {
        self.cnf(&self.lifted.pre, params)
    }

    /// The ground postcondition.
    pub fn post(&self, params: &Params) -> Cnf {
        self.cnf(&self.lifted.post, params)
    }

    /// The ground add effects.
    pub fn add(&self, params: &Params) -> Vec<Atom> {
        self.atoms(&self.lifted.add, params)
    }

    /// The ground delete effects.
    pub fn del(&self, params: &Params) -> Vec<Atom> {
        self.atoms(&self.lifted.del, params)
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

    fn strings(atoms: &[Atom]) -> Vec<String> {
        atoms.iter().map(ToString::to_string).collect()
    }

    /// A planned primitive of `formulas` and `params`.
    fn prim(formulas: Formulas, params: Params) -> PlannedPrimitive {
        PlannedPrimitive {
            index: 0,
            step: 0,
            skill: "s".into(),
            name: "p".into(),
            arm: "left".into(),
            params,
            poses: Poses::new(),
            formulas,
            computes: Vec::new(),
        }
    }

    /// The parameters the planner gives: each bound variable's value, and the
    /// attachments' text for `?attachment` left unbound.
    fn params_of(values: &[Option<Name>], atts: &[&str]) -> Params {
        let vars = ["arm", "attachment", "hole", "part"];
        let mut p: Params = vars
            .iter()
            .zip(values)
            .filter_map(|(k, v)| Some((Name::from(*k), v.clone()?)))
            .collect();
        if values[1].is_none() && !atts.is_empty() {
            p.insert("attachment".into(), atts.join("+").into());
        }
        p
    }

    /// Formulas and the primitive holding them, for `values` and `atts`, with the
    /// parameters the planner gives (so the values are read from them).
    fn planned(values: Vec<Option<Name>>, atts: &[&str]) -> PlannedPrimitive {
        let params = params_of(&values, atts);
        let f = Formulas::lifted(lifted(), values, names(atts), &params);
        assert!(f.values.is_none(), "the parameters give the values");
        prim(f, params)
    }

    /// An unbound `?attachment` ranges over the motion's attachments (one clause, one
    /// effect per attachment); another unbound variable stays a variable.
    #[test]
    fn unbound_attachment_ranges_over_the_attachments() {
        let values = vec![Some("left".into()), None, None, Some("pB".into())];
        let f = planned(values, &["a1", "a2"]);
        assert_eq!(
            text(&f.pre()),
            [
                "attached(a1) | free(left)",
                "attached(a2) | free(left)",
                "holding(pB, left)"
            ]
        );
        assert_eq!(text(&f.post()), ["seated(pB, ?hole)"]);
        assert_eq!(
            strings(&f.add()),
            ["attached(a1)", "attached(a2)", "ready(pB)"]
        );
        assert_eq!(strings(&f.del()), ["holding(pB, left)"]);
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
        let f = planned(values, &["a1", "a2"]);
        assert_eq!(
            text(&f.pre()),
            ["attached(a7) | free(left)", "holding(pB, left)"]
        );
        assert!(f.formulas.atts.is_empty());
        assert_eq!(strings(&f.add()), ["attached(a7)", "ready(pB)"]);
    }

    /// With no attachment to range over, what mentions `?attachment` holds for none.
    #[test]
    fn no_attachments_leave_no_attachment_clause() {
        let values = vec![Some("left".into()), None, None, Some("pB".into())];
        let f = planned(values, &[]);
        assert_eq!(text(&f.pre()), ["holding(pB, left)"]);
        assert_eq!(strings(&f.add()), ["ready(pB)"]);
    }

    /// A parameter the planner gave another value than its variable's makes the
    /// formulas hold the values: they ground from the variables, not the parameter.
    #[test]
    fn a_parameter_unlike_its_variable_keeps_the_values() {
        let values = vec![
            Some("left".into()),
            Some("a7".into()),
            None,
            Some("pB".into()),
        ];
        let mut params = params_of(&values, &[]);
        params.insert("part".into(), "other".into());
        let f = Formulas::lifted(lifted(), values, Vec::new(), &params);
        assert!(f.values.is_some());
        let p = prim(f, params);
        assert_eq!(
            text(&p.pre()),
            ["attached(a7) | free(left)", "holding(pB, left)"]
        );
    }

    /// Primitives are equal when their formulas ground alike, lifted or held ground;
    /// not otherwise.
    #[test]
    fn equality_is_by_the_ground_formulas() {
        let l = planned(
            vec![
                Some("left".into()),
                Some("a7".into()),
                Some("h1".into()),
                Some("pB".into()),
            ],
            &[],
        );
        let ground = Formulas::ground(l.pre(), l.post(), l.add(), l.del());
        let g = prim(ground, l.params.clone());
        assert_eq!(l, g);
        assert_eq!(g, l);
        // the same parameters, another value held for `?part`
        let other = vec![
            Some("left".into()),
            Some("a7".into()),
            Some("h1".into()),
            Some("pC".into()),
        ];
        let m = prim(
            Formulas::lifted(lifted(), other, Vec::new(), &l.params),
            l.params.clone(),
        );
        assert!(m.formulas.values.is_some());
        assert_ne!(l, m);
        assert_ne!(g, m);
    }
}
