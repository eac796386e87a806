//! Differential test: random stratified programs (arities 1–3, constants, repeated and
//! anonymous variables, negation on lower strata, comparisons and bounded assignments
//! over small integers) and random facts. The engine's model must equal the one of a
//! naive bottom-up evaluator written here (nested loops to a fixpoint, stratum by
//! stratum), and every fact's proof must be valid: premises in the model with smaller
//! heights, a rule instance that checks out, absent negated atoms.

use asmkb::rules::{Database, Limits, Model, Origin, Pred, Program, Proof, Source, Term, evaluate};
use proptest::prelude::*;
use std::collections::{BTreeSet, HashMap};

#[derive(Clone, Debug, PartialEq)]
enum T {
    V(usize),
    C(i64),
    Anon,
}

#[derive(Clone, Debug)]
struct Atom {
    pred: usize,
    args: Vec<T>,
}

#[derive(Clone, Copy, Debug)]
enum Op {
    Lt,
    Le,
    Eq,
    Ne,
    Ge,
    Gt,
}

#[derive(Clone, Debug)]
enum Lit {
    Pos(Atom),
    Neg(Atom),
    Cmp(T, Op, T),
    /// `?v = ?w + k` (k may be negative), followed by the guard `0 <= ?v <= 4`.
    Assign(usize, usize, i64),
}

#[derive(Clone, Debug)]
struct Rule {
    head: Atom,
    body: Vec<Lit>,
}

#[derive(Clone, Debug)]
struct Case {
    arity: Vec<usize>,
    level: Vec<usize>,
    rules: Vec<Rule>,
    facts: Vec<(usize, Vec<i64>)>,
}

/// A small deterministic generator (the proptest input is its seed).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
    fn chance(&mut self, percent: u64) -> bool {
        self.next() % 100 < percent
    }
}

const NPRED: usize = 5;
const VALUES: i64 = 4;

fn generate(seed: u64, nrules: usize, nfacts: usize) -> Case {
    let mut g = Rng(seed | 1);
    let arity: Vec<usize> = (0..NPRED).map(|_| 1 + g.below(3)).collect();
    let level: Vec<usize> = (0..NPRED).map(|_| g.below(3)).collect();
    let mut rules = Vec::new();
    for _ in 0..nrules {
        let h = g.below(NPRED);
        let mut body = Vec::new();
        let mut bound: Vec<usize> = Vec::new();
        let mut next_var = 0;
        let npos = 1 + g.below(3);
        for _ in 0..npos {
            // Positive atoms: predicates of the same or a lower level.
            let candidates: Vec<usize> = (0..NPRED).filter(|&p| level[p] <= level[h]).collect();
            let p = candidates[g.below(candidates.len())];
            let args = (0..arity[p])
                .map(|_| {
                    if g.chance(15) {
                        T::C(g.below(VALUES as usize) as i64)
                    } else if g.chance(8) {
                        T::Anon
                    } else if !bound.is_empty() && g.chance(50) {
                        T::V(bound[g.below(bound.len())])
                    } else {
                        let v = next_var;
                        next_var += 1;
                        bound.push(v);
                        T::V(v)
                    }
                })
                .collect();
            body.push(Lit::Pos(Atom { pred: p, args }));
        }
        if !bound.is_empty() && g.chance(30) {
            let v = next_var;
            let w = bound[g.below(bound.len())];
            body.push(Lit::Assign(v, w, g.below(3) as i64 - 1));
            bound.push(v);
        }
        let lower: Vec<usize> = (0..NPRED).filter(|&p| level[p] < level[h]).collect();
        if !lower.is_empty() && g.chance(50) {
            let p = lower[g.below(lower.len())];
            let args = (0..arity[p])
                .map(|_| {
                    if g.chance(20) {
                        T::C(g.below(VALUES as usize) as i64)
                    } else if g.chance(20) || bound.is_empty() {
                        T::Anon
                    } else {
                        T::V(bound[g.below(bound.len())])
                    }
                })
                .collect();
            body.push(Lit::Neg(Atom { pred: p, args }));
        }
        if !bound.is_empty() && g.chance(40) {
            let ops = [Op::Lt, Op::Le, Op::Eq, Op::Ne, Op::Ge, Op::Gt];
            let a = T::V(bound[g.below(bound.len())]);
            let b = if g.chance(50) {
                T::V(bound[g.below(bound.len())])
            } else {
                T::C(g.below(VALUES as usize) as i64)
            };
            body.push(Lit::Cmp(a, ops[g.below(6)], b));
        }
        let head_args = (0..arity[h])
            .map(|_| {
                if bound.is_empty() || g.chance(10) {
                    T::C(g.below(VALUES as usize) as i64)
                } else {
                    T::V(bound[g.below(bound.len())])
                }
            })
            .collect();
        rules.push(Rule {
            head: Atom {
                pred: h,
                args: head_args,
            },
            body,
        });
    }
    let facts = (0..nfacts)
        .map(|_| {
            let p = g.below(NPRED);
            (
                p,
                (0..arity[p])
                    .map(|_| g.below(VALUES as usize) as i64)
                    .collect(),
            )
        })
        .collect();
    Case {
        arity,
        level,
        rules,
        facts,
    }
}

fn show_t(t: &T) -> String {
    match t {
        T::V(v) => format!("?v{v}"),
        T::C(c) => c.to_string(),
        T::Anon => "_".into(),
    }
}

fn show_atom(a: &Atom) -> String {
    format!(
        "p{}({})",
        a.pred,
        a.args.iter().map(show_t).collect::<Vec<_>>().join(", ")
    )
}

fn program_text(case: &Case) -> String {
    let mut s = String::new();
    for (i, r) in case.rules.iter().enumerate() {
        let body: Vec<String> = r
            .body
            .iter()
            .map(|l| match l {
                Lit::Pos(a) => show_atom(a),
                Lit::Neg(a) => format!("~{}", show_atom(a)),
                Lit::Cmp(a, op, b) => {
                    let o = match op {
                        Op::Lt => "<",
                        Op::Le => "<=",
                        Op::Eq => "=",
                        Op::Ne => "!=",
                        Op::Ge => ">=",
                        Op::Gt => ">",
                    };
                    format!("{} {o} {}", show_t(a), show_t(b))
                }
                Lit::Assign(v, w, k) => format!("?v{v} = ?v{w} + {k}, ?v{v} >= 0, ?v{v} <= 4"),
            })
            .collect();
        s.push_str(&format!(
            "[r{i}] {} :- {} .\n",
            show_atom(&r.head),
            body.join(", ")
        ));
    }
    s
}

type Facts = HashMap<usize, BTreeSet<Vec<i64>>>;

fn holds(op: Op, a: i64, b: i64) -> bool {
    match op {
        Op::Lt => a < b,
        Op::Le => a <= b,
        Op::Eq => a == b,
        Op::Ne => a != b,
        Op::Ge => a >= b,
        Op::Gt => a > b,
    }
}

fn value(t: &T, env: &HashMap<usize, i64>) -> Option<i64> {
    match t {
        T::V(v) => env.get(v).copied(),
        T::C(c) => Some(*c),
        T::Anon => None,
    }
}

/// Matches `atom` against `row`, extending `env`.
fn matches(atom: &Atom, row: &[i64], env: &mut HashMap<usize, i64>) -> bool {
    for (t, &x) in atom.args.iter().zip(row) {
        match t {
            T::C(c) if *c != x => return false,
            T::V(v) => match env.get(v) {
                Some(&y) if y != x => return false,
                Some(_) => {}
                None => {
                    env.insert(*v, x);
                }
            },
            _ => {}
        }
    }
    true
}

fn present(atom: &Atom, env: &HashMap<usize, i64>, facts: &Facts) -> bool {
    facts.get(&atom.pred).is_some_and(|rows| {
        rows.iter().any(|r| {
            let mut e = env.clone();
            matches(atom, r, &mut e)
        })
    })
}

/// All solutions of the body, in order of literals (the naive way).
fn solutions(
    body: &[Lit],
    env: HashMap<usize, i64>,
    facts: &Facts,
    out: &mut Vec<HashMap<usize, i64>>,
) {
    let Some((first, rest)) = body.split_first() else {
        out.push(env);
        return;
    };
    match first {
        Lit::Pos(a) => {
            let rows: Vec<Vec<i64>> = facts
                .get(&a.pred)
                .map(|r| r.iter().cloned().collect())
                .unwrap_or_default();
            for r in rows {
                let mut e = env.clone();
                if matches(a, &r, &mut e) {
                    solutions(rest, e, facts, out);
                }
            }
        }
        // Literals other than positive atoms are placed after the positive atoms.
        Lit::Neg(a) => {
            if !present(a, &env, facts) {
                solutions(rest, env, facts, out);
            }
        }
        Lit::Cmp(a, op, b) => {
            if holds(*op, value(a, &env).unwrap(), value(b, &env).unwrap()) {
                solutions(rest, env, facts, out);
            }
        }
        Lit::Assign(v, w, k) => {
            let x = env[w] + k;
            if (0..=4).contains(&x) {
                let mut e = env;
                e.insert(*v, x);
                solutions(rest, e, facts, out);
            }
        }
    }
}

fn reference(case: &Case) -> Facts {
    let mut facts: Facts = HashMap::new();
    for (p, row) in &case.facts {
        facts.entry(*p).or_default().insert(row.clone());
    }
    // A predicate's stratum: the level of the rules deriving it (levels are the strata
    // by construction, as negation goes to strictly lower levels).
    for level in 0..3 {
        loop {
            let mut new = Vec::new();
            for r in case
                .rules
                .iter()
                .filter(|r| case.level[r.head.pred] == level)
            {
                let mut sols = Vec::new();
                solutions(&r.body, HashMap::new(), &facts, &mut sols);
                for env in sols {
                    let row: Vec<i64> = r
                        .head
                        .args
                        .iter()
                        .map(|t| value(t, &env).unwrap())
                        .collect();
                    if !facts.get(&r.head.pred).is_some_and(|s| s.contains(&row)) {
                        new.push((r.head.pred, row));
                    }
                }
            }
            if new.is_empty() {
                break;
            }
            for (p, row) in new {
                facts.entry(p).or_default().insert(row);
            }
        }
    }
    facts
}

fn pred(p: usize) -> Pred {
    Pred::name(&format!("p{p}"))
}

fn ints(args: &[Term]) -> Vec<i64> {
    args.iter()
        .map(|t| match t {
            Term::Int(i) => *i,
            other => panic!("not an integer: {other:?}"),
        })
        .collect()
}

/// Checks the top node of a proof against the rule it names.
fn check_proof(case: &Case, model: &Model, proof: &Proof, base: &Facts) -> Result<(), String> {
    let fact = ints(&proof.args);
    let p: usize = match &proof.pred {
        Pred::Name(n) => n[1..].parse().unwrap(),
        other => return Err(format!("unexpected predicate {other:?}")),
    };
    let h = model
        .height(&proof.pred, &proof.args)
        .ok_or("the fact is not in the model")?;
    let Some(rule_ref) = &proof.rule else {
        if !base.get(&p).is_some_and(|s| s.contains(&fact)) {
            return Err(format!("{} has no rule but is not a base fact", proof.fact));
        }
        if h != 0 || proof.origin.is_none() {
            return Err(format!(
                "base fact {} has height {h} / origin {:?}",
                proof.fact, proof.origin
            ));
        }
        return Ok(());
    };
    let ri: usize = rule_ref.name[1..].parse().unwrap();
    let rule = &case.rules[ri];
    if rule.head.pred != p {
        return Err(format!(
            "rule {} does not derive {}",
            rule_ref.name, proof.fact
        ));
    }
    let mut env = HashMap::new();
    if !matches(&rule.head, &fact, &mut env) {
        return Err(format!(
            "head of {} does not match {}",
            rule_ref.name, proof.fact
        ));
    }
    let positives: Vec<&Atom> = rule
        .body
        .iter()
        .filter_map(|l| match l {
            Lit::Pos(a) => Some(a),
            _ => None,
        })
        .collect();
    if positives.len() != proof.premises.len() {
        return Err(format!(
            "{}: {} premises for {} atoms",
            proof.fact,
            proof.premises.len(),
            positives.len()
        ));
    }
    for (a, q) in positives.iter().zip(&proof.premises) {
        if q.pred != pred(a.pred) {
            return Err(format!(
                "premise {} does not match {}",
                q.fact,
                show_atom(a)
            ));
        }
        let qh = model
            .height(&q.pred, &q.args)
            .ok_or_else(|| format!("premise {} not in the model", q.fact))?;
        if qh >= h {
            return Err(format!(
                "premise {} has height {qh} >= {h} of {}",
                q.fact, proof.fact
            ));
        }
        if !matches(a, &ints(&q.args), &mut env) {
            return Err(format!(
                "premise {} does not unify with {}",
                q.fact,
                show_atom(a)
            ));
        }
    }
    let mut model_facts: Facts = HashMap::new();
    for q in 0..NPRED {
        model_facts.insert(q, model.facts(&pred(q)).iter().map(|f| ints(f)).collect());
    }
    for l in &rule.body {
        match l {
            Lit::Pos(_) => {}
            Lit::Neg(a) => {
                if present(a, &env, &model_facts) {
                    return Err(format!(
                        "{}: negated {} is present",
                        proof.fact,
                        show_atom(a)
                    ));
                }
            }
            Lit::Cmp(a, op, b) => {
                if !holds(*op, value(a, &env).unwrap(), value(b, &env).unwrap()) {
                    return Err(format!("{}: comparison fails", proof.fact));
                }
            }
            Lit::Assign(v, w, k) => {
                let x = env[w] + k;
                if !(0..=4).contains(&x) || env.get(v).is_some_and(|y| *y != x) {
                    return Err(format!("{}: assignment fails", proof.fact));
                }
                env.insert(*v, x);
            }
        }
    }
    Ok(())
}

fn run_case(seed: u64, nrules: usize, nfacts: usize) -> Result<(), TestCaseError> {
    let case = generate(seed, nrules, nfacts);
    let text = program_text(&case);
    let program = Program::parse(&[Source::new("gen.dl", text.clone())])
        .map_err(|e| TestCaseError::fail(format!("{e:?}\n{text}")))?;
    let mut db = Database::new();
    let o = db.add_origin(Origin {
        file: "facts".into(),
        line: None,
    });
    for (p, row) in &case.facts {
        let args: Vec<Term> = row.iter().map(|&i| Term::Int(i)).collect();
        db.add(&pred(*p), &args, o);
    }
    let model = evaluate(&program, db, &Limits::default())
        .map_err(|e| TestCaseError::fail(e.to_string()))?;
    let expected = reference(&case);
    let mut base: Facts = HashMap::new();
    for (p, row) in &case.facts {
        base.entry(*p).or_default().insert(row.clone());
    }
    for p in 0..NPRED {
        let got: BTreeSet<Vec<i64>> = model.facts(&pred(p)).iter().map(|f| ints(f)).collect();
        let want = expected.get(&p).cloned().unwrap_or_default();
        prop_assert_eq!(
            &got,
            &want,
            "predicate p{} differs\nprogram:\n{}\nfacts: {:?}",
            p,
            text,
            case.facts
        );
        prop_assert_eq!(got.len(), model.count(&pred(p)));
        for f in &got {
            let args: Vec<Term> = f.iter().map(|&i| Term::Int(i)).collect();
            let proof = model
                .explain(&pred(p), &args)
                .ok_or_else(|| TestCaseError::fail(format!("no proof for p{p}{f:?}\n{text}")))?;
            check_proof(&case, &model, &proof, &base).map_err(|e| {
                TestCaseError::fail(format!("{e}\nprogram:\n{text}\nproof:\n{proof}"))
            })?;
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn engine_matches_naive_evaluation(seed in any::<u64>(), nrules in 1usize..8, nfacts in 0usize..25) {
        run_case(seed, nrules, nfacts)?;
    }
}

/// The generator really produces the interesting cases.
#[test]
fn generator_covers_the_language() {
    let (mut neg, mut cmp, mut assign, mut anon, mut consts, mut recursive) = (0, 0, 0, 0, 0, 0);
    for seed in 1..200u64 {
        let case = generate(seed * 7919, 6, 20);
        let text = program_text(&case);
        neg += text.matches('~').count();
        cmp += text.matches(" != ").count() + text.matches(" < ").count();
        assign += text.matches(" + ").count();
        anon += text.matches('_').count();
        consts += text.matches("(0").count() + text.matches(", 1").count();
        recursive += case
            .rules
            .iter()
            .filter(|r| {
                r.body
                    .iter()
                    .any(|l| matches!(l, Lit::Pos(a) if a.pred == r.head.pred))
            })
            .count();
        let _ = &case.arity;
    }
    assert!(neg > 50 && cmp > 50 && assign > 50 && anon > 50 && consts > 50 && recursive > 50);
}
