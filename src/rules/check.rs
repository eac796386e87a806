//! Static checks of a parsed program: variables are numbered, assignments are
//! recognised (`?d = ?a - ?b` where `?d` is not bound otherwise), and every rule is
//! checked for safety and arity; then the predicate dependency graph is stratified.
//!
//! Safety: every variable of the head, of a negated atom (except `_`) and of a
//! comparison must be bound by a positive body atom or by an assignment whose inputs
//! are bound.
//!
//! Stratification: the strongly connected components of the graph "head depends on body
//! predicate" must contain no negative edge; the stratum of a component is the longest
//! path of negative edges below it.

use super::error::RuleError;
use super::syntax::{AstAtom, AstExpr, AstLit, AstRule, AstTerm};
use super::term::{BinOp, CmpOp, Pred, Prefixes, Term};
use crate::diag::Location;
use std::collections::{HashMap, HashSet, VecDeque};

#[derive(Debug, Clone)]
pub(crate) enum Arg {
    Var(usize),
    Const(Term),
}

#[derive(Debug, Clone)]
pub(crate) struct Atom {
    pub pred: Pred,
    pub args: Vec<Arg>,
}

#[derive(Debug, Clone)]
pub(crate) enum Expr {
    Var(usize),
    Const(Term),
    Neg(Box<Expr>),
    Abs(Box<Expr>),
    Bin(BinOp, Box<Expr>, Box<Expr>),
}

#[derive(Debug, Clone)]
pub(crate) enum Lit {
    Pos(Atom),
    Neg(Atom),
    Cmp {
        lhs: Expr,
        op: CmpOp,
        rhs: Expr,
    },
    /// `?var = expr`, binding `?var`.
    Assign {
        var: usize,
        expr: Expr,
    },
}

/// A checked rule with one head atom.
#[derive(Debug, Clone)]
pub(crate) struct Rule {
    pub name: String,
    pub file: String,
    pub line: usize,
    pub head: Atom,
    pub body: Vec<Lit>,
    /// Variable names without `?` (`_` for anonymous ones).
    pub var_names: Vec<String>,
    pub stratum: usize,
    /// The strongly connected component of the head predicate, numbered dependencies
    /// first: the evaluation order (finer than the strata, which only count negation).
    pub component: usize,
}

/// A fact stated in a rule file.
#[derive(Debug, Clone)]
pub(crate) struct Fact {
    pub pred: Pred,
    pub args: Vec<Term>,
    pub file: String,
    pub line: usize,
}

#[derive(Debug, Clone, Default)]
pub(crate) struct Checked {
    pub rules: Vec<Rule>,
    pub facts: Vec<Fact>,
    pub arities: HashMap<Pred, usize>,
    pub n_strata: usize,
    /// Component of every predicate that is the head of a rule (see [`Rule::component`]).
    pub components: HashMap<Pred, usize>,
    pub n_components: usize,
    /// The predicate of every body atom, with where it is written.
    pub body_atoms: Vec<(Pred, Location)>,
}

struct Arities {
    map: HashMap<Pred, (usize, Location)>,
}

impl Arities {
    fn register(
        &mut self,
        atom: &AstAtom,
        prefixes: &Prefixes,
        errors: &mut Vec<RuleError>,
    ) -> bool {
        let arity = atom.args.len();
        if matches!(atom.pred, Pred::Iri(_)) && arity != 2 {
            errors.push(RuleError::IriArity {
                loc: atom.loc.clone(),
                pred: atom.pred.display(prefixes).to_string(),
                arity,
            });
            return false;
        }
        match self.map.get(&atom.pred) {
            Some((a, first)) if *a != arity => {
                errors.push(RuleError::ArityClash {
                    loc: atom.loc.clone(),
                    pred: atom.pred.display(prefixes).to_string(),
                    arity,
                    first: first.clone(),
                    first_arity: *a,
                });
                false
            }
            Some(_) => true,
            None => {
                self.map
                    .insert(atom.pred.clone(), (arity, atom.loc.clone()));
                true
            }
        }
    }
}

/// Numbering of the variables of one rule.
struct Vars {
    names: Vec<String>,
    ids: HashMap<String, usize>,
}

impl Vars {
    fn id(&mut self, name: &str) -> usize {
        if let Some(&i) = self.ids.get(name) {
            return i;
        }
        self.fresh(name)
    }
    fn fresh(&mut self, name: &str) -> usize {
        self.names.push(name.to_string());
        let i = self.names.len() - 1;
        if name != "_" {
            self.ids.insert(name.to_string(), i);
        }
        i
    }
}

fn term_vars<'a>(t: &'a AstTerm, out: &mut Vec<(&'a str, &'a Location)>) {
    if let AstTerm::Var(v, loc) = t {
        out.push((v.as_str(), loc));
    }
}

fn expr_vars<'a>(
    e: &'a AstExpr,
    out: &mut Vec<(&'a str, &'a Location)>,
    anon: &mut Option<&'a Location>,
) {
    match e {
        AstExpr::Term(AstTerm::Anon(loc)) => {
            anon.get_or_insert(loc);
        }
        AstExpr::Term(t) => term_vars(t, out),
        AstExpr::Neg(e) | AstExpr::Abs(e) => expr_vars(e, out, anon),
        AstExpr::Bin(_, a, b) => {
            expr_vars(a, out, anon);
            expr_vars(b, out, anon);
        }
    }
}

fn lone_var(e: &AstExpr) -> Option<&str> {
    match e {
        AstExpr::Term(AstTerm::Var(v, _)) => Some(v),
        _ => None,
    }
}

fn unsafe_var(loc: &Location, var: &str, context: &'static str) -> RuleError {
    RuleError::UnsafeVariable {
        loc: loc.clone(),
        var: if var == "_" {
            "_".into()
        } else {
            format!("?{var}")
        },
        context,
    }
}

/// Checks and converts the parsed files. `prefixes` is used to name predicates in
/// messages.
pub(crate) fn check(
    files: &[(String, Vec<AstRule>)],
    prefixes: &Prefixes,
    errors: &mut Vec<RuleError>,
) -> Checked {
    let mut arities = Arities {
        map: HashMap::new(),
    };
    let mut out = Checked::default();
    for (file, rules) in files {
        for r in rules {
            let before = errors.len();
            let mut atoms_ok = true;
            for h in &r.heads {
                atoms_ok &= arities.register(h, prefixes, errors);
            }
            for l in r.body.iter().flatten() {
                if let AstLit::Pos(a) | AstLit::Neg(a) = l {
                    atoms_ok &= arities.register(a, prefixes, errors);
                    out.body_atoms.push((a.pred.clone(), a.loc.clone()));
                }
            }
            let Some(body) = &r.body else {
                // A fact: every argument must be a constant.
                for h in &r.heads {
                    let mut args = Vec::new();
                    for a in &h.args {
                        match a {
                            AstTerm::Const(t) => args.push(t.clone()),
                            AstTerm::Var(v, loc) => errors.push(unsafe_var(loc, v, "in a fact")),
                            AstTerm::Anon(loc) => errors.push(unsafe_var(loc, "_", "in a fact")),
                        }
                    }
                    if errors.len() == before && atoms_ok {
                        out.facts.push(Fact {
                            pred: h.pred.clone(),
                            args,
                            file: file.clone(),
                            line: h.loc.line,
                        });
                    }
                }
                continue;
            };
            let converted = convert_rule(file, r, body, errors);
            if errors.len() == before
                && atoms_ok
                && let Some(rules) = converted
            {
                out.rules.extend(rules);
            }
        }
    }
    out.arities = arities.map.into_iter().map(|(p, (a, _))| (p, a)).collect();
    stratify(&mut out, prefixes, errors, files);
    out
}

fn convert_rule(
    file: &str,
    r: &AstRule,
    body: &[AstLit],
    errors: &mut Vec<RuleError>,
) -> Option<Vec<Rule>> {
    let before = errors.len();
    // 1. Variables bound by positive atoms.
    let mut bound: HashSet<&str> = HashSet::new();
    for l in body {
        if let AstLit::Pos(a) = l {
            for t in &a.args {
                if let AstTerm::Var(v, _) = t {
                    bound.insert(v);
                }
            }
        }
    }
    // 2. Assignments, to a fixpoint: `?v = e` (or `e = ?v`) with `?v` unbound and `e`
    //    over bound variables binds `?v`.
    let mut assign: HashMap<usize, (bool /* lhs is the variable */,)> = HashMap::new();
    loop {
        let mut changed = false;
        for (i, l) in body.iter().enumerate() {
            let AstLit::Cmp(lhs, CmpOp::Eq, rhs) = l else {
                continue;
            };
            if assign.contains_key(&i) {
                continue;
            }
            let all_bound = |e: &AstExpr, bound: &HashSet<&str>| {
                let mut vs = Vec::new();
                let mut anon = None;
                expr_vars(e, &mut vs, &mut anon);
                anon.is_none() && vs.iter().all(|(v, _)| bound.contains(v))
            };
            if let Some(v) = lone_var(lhs)
                && !bound.contains(v)
                && all_bound(rhs, &bound)
            {
                bound.insert(v);
                assign.insert(i, (true,));
                changed = true;
            } else if let Some(v) = lone_var(rhs)
                && !bound.contains(v)
                && all_bound(lhs, &bound)
            {
                bound.insert(v);
                assign.insert(i, (false,));
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    // 3. Safety.
    let mut reported: HashSet<String> = HashSet::new();
    let mut check_bound =
        |v: &str, loc: &Location, ctx: &'static str, errors: &mut Vec<RuleError>| {
            if !bound.contains(v) && reported.insert(v.to_string()) {
                errors.push(unsafe_var(loc, v, ctx));
            }
        };
    for h in &r.heads {
        for t in &h.args {
            match t {
                AstTerm::Var(v, loc) => check_bound(v, loc, "in the head", errors),
                AstTerm::Anon(loc) => errors.push(unsafe_var(loc, "_", "in the head")),
                AstTerm::Const(_) => {}
            }
        }
    }
    for (i, l) in body.iter().enumerate() {
        match l {
            AstLit::Neg(a) => {
                for t in &a.args {
                    if let AstTerm::Var(v, loc) = t {
                        check_bound(v, loc, "in a negated atom", errors);
                    }
                }
            }
            AstLit::Cmp(lhs, _, rhs) if !assign.contains_key(&i) => {
                let mut vs = Vec::new();
                let mut anon = None;
                expr_vars(lhs, &mut vs, &mut anon);
                expr_vars(rhs, &mut vs, &mut anon);
                if let Some(loc) = anon {
                    errors.push(unsafe_var(loc, "_", "in a comparison"));
                }
                for (v, loc) in vs {
                    check_bound(v, loc, "in a comparison", errors);
                }
            }
            _ => {}
        }
    }
    if errors.len() != before {
        return None;
    }
    // 4. Conversion.
    let mut vars = Vars {
        names: Vec::new(),
        ids: HashMap::new(),
    };
    let conv_atom = |a: &AstAtom, vars: &mut Vars| Atom {
        pred: a.pred.clone(),
        args: a
            .args
            .iter()
            .map(|t| match t {
                AstTerm::Var(v, _) => Arg::Var(vars.id(v)),
                AstTerm::Anon(_) => Arg::Var(vars.fresh("_")),
                AstTerm::Const(c) => Arg::Const(c.clone()),
            })
            .collect(),
    };
    fn conv_expr(e: &AstExpr, vars: &mut Vars) -> Expr {
        match e {
            AstExpr::Term(AstTerm::Var(v, _)) => Expr::Var(vars.id(v)),
            AstExpr::Term(AstTerm::Anon(_)) => Expr::Var(vars.fresh("_")),
            AstExpr::Term(AstTerm::Const(c)) => Expr::Const(c.clone()),
            AstExpr::Neg(e) => Expr::Neg(Box::new(conv_expr(e, vars))),
            AstExpr::Abs(e) => Expr::Abs(Box::new(conv_expr(e, vars))),
            AstExpr::Bin(op, a, b) => Expr::Bin(
                *op,
                Box::new(conv_expr(a, vars)),
                Box::new(conv_expr(b, vars)),
            ),
        }
    }
    let mut lits = Vec::new();
    for (i, l) in body.iter().enumerate() {
        lits.push(match l {
            AstLit::Pos(a) => Lit::Pos(conv_atom(a, &mut vars)),
            AstLit::Neg(a) => Lit::Neg(conv_atom(a, &mut vars)),
            AstLit::Cmp(lhs, op, rhs) => match assign.get(&i) {
                Some((true,)) => Lit::Assign {
                    var: vars.id(lone_var(lhs).unwrap()),
                    expr: conv_expr(rhs, &mut vars),
                },
                Some((false,)) => Lit::Assign {
                    var: vars.id(lone_var(rhs).unwrap()),
                    expr: conv_expr(lhs, &mut vars),
                },
                None => Lit::Cmp {
                    lhs: conv_expr(lhs, &mut vars),
                    op: *op,
                    rhs: conv_expr(rhs, &mut vars),
                },
            },
        });
    }
    let heads: Vec<Atom> = r.heads.iter().map(|h| conv_atom(h, &mut vars)).collect();
    let name = r
        .name
        .clone()
        .unwrap_or_else(|| format!("{}:{}", file, r.loc.line));
    Some(
        heads
            .into_iter()
            .map(|head| Rule {
                name: name.clone(),
                file: file.to_string(),
                line: r.loc.line,
                head,
                body: lits.clone(),
                var_names: vars.names.clone(),
                stratum: 0,
                component: 0,
            })
            .collect(),
    )
}

/// Strongly connected components, dependencies before dependents (Tarjan, iterative).
pub(crate) fn sccs(adj: &[Vec<(usize, bool)>]) -> Vec<Vec<usize>> {
    let n = adj.len();
    let mut index = vec![usize::MAX; n];
    let mut low = vec![0; n];
    let mut on_stack = vec![false; n];
    let mut stack = Vec::new();
    let mut out = Vec::new();
    let mut next = 0;
    for root in 0..n {
        if index[root] != usize::MAX {
            continue;
        }
        let mut call: Vec<(usize, usize)> = vec![(root, 0)];
        index[root] = next;
        low[root] = next;
        next += 1;
        stack.push(root);
        on_stack[root] = true;
        while let Some(&mut (v, ref mut ei)) = call.last_mut() {
            if *ei < adj[v].len() {
                let w = adj[v][*ei].0;
                *ei += 1;
                if index[w] == usize::MAX {
                    index[w] = next;
                    low[w] = next;
                    next += 1;
                    stack.push(w);
                    on_stack[w] = true;
                    call.push((w, 0));
                } else if on_stack[w] {
                    low[v] = low[v].min(index[w]);
                }
            } else {
                call.pop();
                if let Some(&(u, _)) = call.last() {
                    low[u] = low[u].min(low[v]);
                }
                if low[v] == index[v] {
                    let mut comp = Vec::new();
                    loop {
                        let w = stack.pop().unwrap();
                        on_stack[w] = false;
                        comp.push(w);
                        if w == v {
                            break;
                        }
                    }
                    out.push(comp);
                }
            }
        }
    }
    out
}

fn stratify(
    out: &mut Checked,
    prefixes: &Prefixes,
    errors: &mut Vec<RuleError>,
    files: &[(String, Vec<AstRule>)],
) {
    let mut ids: HashMap<Pred, usize> = HashMap::new();
    let mut preds: Vec<Pred> = Vec::new();
    let mut id = |p: &Pred, preds: &mut Vec<Pred>| {
        *ids.entry(p.clone()).or_insert_with(|| {
            preds.push(p.clone());
            preds.len() - 1
        })
    };
    let mut edges: Vec<(usize, usize, bool, usize)> = Vec::new(); // head, body, negative, rule
    for (ri, r) in out.rules.iter().enumerate() {
        let h = id(&r.head.pred, &mut preds);
        for l in &r.body {
            match l {
                Lit::Pos(a) => edges.push((h, id(&a.pred, &mut preds), false, ri)),
                Lit::Neg(a) => edges.push((h, id(&a.pred, &mut preds), true, ri)),
                _ => {}
            }
        }
    }
    let n = preds.len();
    let mut adj = vec![Vec::new(); n];
    for &(h, b, neg, _) in &edges {
        adj[h].push((b, neg));
    }
    let comps = sccs(&adj);
    let mut comp_of = vec![0; n];
    for (c, members) in comps.iter().enumerate() {
        for &m in members {
            comp_of[m] = c;
        }
    }
    // Negative edges inside a component.
    let mut reported = HashSet::new();
    for &(h, b, neg, ri) in &edges {
        if !neg || comp_of[h] != comp_of[b] || !reported.insert(comp_of[h]) {
            continue;
        }
        // Path b ->* h inside the component.
        let c = comp_of[h];
        let mut prev: HashMap<usize, (usize, bool)> = HashMap::new();
        let mut queue = VecDeque::from([b]);
        let mut seen = HashSet::from([b]);
        while let Some(u) = queue.pop_front() {
            if u == h {
                break;
            }
            for &(w, wneg) in &adj[u] {
                if comp_of[w] == c && seen.insert(w) {
                    prev.insert(w, (u, wneg));
                    queue.push_back(w);
                }
            }
        }
        let mut path = Vec::new(); // (pred, reached negatively)
        let mut cur = h;
        while cur != b {
            let (p, wneg) = prev[&cur];
            path.push((cur, wneg));
            cur = p;
        }
        path.reverse();
        let name = |p: usize| preds[p].display(prefixes).to_string();
        let mut cycle = format!("{} -> ~{}", name(h), name(b));
        for (p, wneg) in path {
            cycle.push_str(&format!(" -> {}{}", if wneg { "~" } else { "" }, name(p)));
        }
        // Location: the negated atom in the rule.
        let r = &out.rules[ri];
        let loc = negation_location(files, r, &preds[b])
            .unwrap_or_else(|| Location::new(r.file.clone(), r.line, 0));
        errors.push(RuleError::Unstratifiable { loc, cycle });
    }
    // Strata: longest path of negative edges (components come dependencies first).
    let mut stratum = vec![0usize; comps.len()];
    for (c, members) in comps.iter().enumerate() {
        let mut s = 0;
        for &m in members {
            for &(w, neg) in &adj[m] {
                if comp_of[w] != c {
                    s = s.max(stratum[comp_of[w]] + usize::from(neg));
                }
            }
        }
        stratum[c] = s;
    }
    for r in &mut out.rules {
        r.component = comp_of[ids[&r.head.pred]];
        r.stratum = stratum[r.component];
        out.components.insert(r.head.pred.clone(), r.component);
    }
    out.n_strata = out.rules.iter().map(|r| r.stratum + 1).max().unwrap_or(0);
    out.n_components = comps.len();
}

fn negation_location(files: &[(String, Vec<AstRule>)], r: &Rule, pred: &Pred) -> Option<Location> {
    let (_, rules) = files.iter().find(|(f, _)| *f == r.file)?;
    let ast = rules
        .iter()
        .find(|a| a.loc.line == r.line && a.body.is_some())?;
    ast.body.iter().flatten().find_map(|l| match l {
        AstLit::Neg(a) if a.pred == *pred => Some(a.loc.clone()),
        _ => None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rules::syntax::parse_file;

    fn run(text: &str) -> (Checked, Vec<RuleError>) {
        let mut errors = Vec::new();
        let f = parse_file("t.dl", text, &mut errors);
        assert!(errors.is_empty(), "{errors:?}");
        let c = check(
            &[("t.dl".to_string(), f.rules)],
            &Prefixes::new(),
            &mut errors,
        );
        (c, errors)
    }

    #[test]
    fn assignments_are_recognised() {
        let (c, e) = run("p(?g) :- q(?a, ?b), ?g = ?a - ?b, ?g >= 0.0, ?h = ?g * 2, ?h < 9 .");
        assert!(e.is_empty(), "{e:?}");
        let body = &c.rules[0].body;
        assert!(matches!(body[1], Lit::Assign { .. }));
        assert!(matches!(body[2], Lit::Cmp { .. }));
        assert!(matches!(body[3], Lit::Assign { .. }));
    }

    #[test]
    fn unsafe_variables() {
        let (_, e) =
            run("p(?x, ?y) :- q(?x) .\nr(?x) :- q(?x), ~s(?z) .\nt(?x) :- q(?x), ?z > 1 .");
        let codes: Vec<_> = e
            .iter()
            .map(|e| (e.code(), e.location().line, e.location().column))
            .collect();
        assert_eq!(
            codes,
            vec![
                ("unsafe-variable", 1, 7),
                ("unsafe-variable", 2, 20),
                ("unsafe-variable", 3, 17)
            ]
        );
    }

    #[test]
    fn strata_and_cycles() {
        let (c, e) = run("a(?x) :- b(?x), ~c(?x) .\nc(?x) :- d(?x) .\nb(?x) :- a(?x) .");
        assert!(e.is_empty(), "{e:?}");
        let stratum = |p: &str| {
            c.rules
                .iter()
                .find(|r| r.head.pred == Pred::name(p))
                .unwrap()
                .stratum
        };
        assert_eq!(stratum("c"), 0);
        assert_eq!(stratum("a"), 1);
        assert_eq!(c.n_strata, 2);
        let (_, e) = run("p(?x) :- d(?x), ~q(?x) .\nq(?x) :- r(?x) .\nr(?x) :- p(?x) .");
        assert_eq!(e.len(), 1);
        assert_eq!(e[0].code(), "unstratifiable");
        assert!(e[0].to_string().contains("p -> ~q -> r -> p"), "{}", e[0]);
        assert_eq!((e[0].location().line, e[0].location().column), (1, 18));
    }

    #[test]
    fn arities() {
        let (_, e) = run("p(?x) :- q(?x, ?y) .\nr(?x) :- q(?x) .\ns(?x) :- rdf:type(?x) .");
        assert_eq!(e.len(), 2);
        assert_eq!(e[0].code(), "arity-clash");
        assert!(e[0].to_string().contains("t.dl:1:10"), "{}", e[0]);
        assert_eq!(e[1].code(), "iri-arity");
    }
}
