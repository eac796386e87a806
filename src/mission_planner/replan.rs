//! Replanning from a contingent state: which attachments the done ones made
//! impossible, the class of the contingency, and the repaired plan (see the module docs
//! of [`super`]).

use super::build::{self, Ctx, Edge, Scope, StepGraph, Why};
use super::error::PlanError;
use super::order::{self, Laid, Spec};
use super::{
    BlockRelation, Blocking, Contingency, ContingencyOrder, KnowledgeAxis, MissionPlan,
    PlanProblem, Regrounding, StepKind, direction_label,
};

/// Replans from the state where the attachments `done` (indices, in the order they were
/// done) are made: pi with the done steps marked when the state is consistent with it,
/// else the repaired plan with its [`Contingency`].
pub fn replan(problem: &PlanProblem, done: &[usize]) -> Result<MissionPlan, PlanError> {
    let ctx = Ctx::new(problem)?;
    let pos = done_positions(problem, done)?;
    let pi = build::build(&ctx, &Scope::nominal(problem))?;
    let blocks = find_blocks(&ctx, &pi, &pos);
    if blocks.is_empty() {
        return Ok(continue_pi(&ctx, pi, &pos));
    }
    let repair = classify(&ctx, &blocks, &pos)?;
    repaired(&ctx, &pi, done, repair)
}

/// The position of each attachment in `done`, checking every index and repetition.
fn done_positions(p: &PlanProblem, done: &[usize]) -> Result<Vec<Option<usize>>, PlanError> {
    let n = p.attachments.len();
    let mut pos = vec![None; n];
    for (i, &a) in done.iter().enumerate() {
        if a >= n {
            return Err(PlanError::UnknownDone { index: a, count: n });
        }
        if let Some(first) = pos[a] {
            return Err(PlanError::DoneTwice {
                attachment: p.attachments[a].id.clone(),
                first,
                second: i,
                loc: p.attachments[a].loc.clone(),
            });
        }
        pos[a] = Some(i);
    }
    Ok(pos)
}

/// "done `done` makes `blocked` impossible", with indices.
#[derive(Debug, Clone, PartialEq)]
struct Block {
    blocked: usize,
    done: usize,
    part: String,
    relation: BlockRelation,
    loc: crate::diag::Location,
}

/// Every not-done attachment a done one makes impossible, by blocked attachment (file
/// order), then by when the blocking one was done.
fn find_blocks(ctx: &Ctx, pi: &StepGraph, pos: &[Option<usize>]) -> Vec<Block> {
    let mut blocks: Vec<Block> = ctx
        .p
        .must_precede
        .iter()
        .filter(|e| pos[e.after].is_some() && pos[e.before].is_none())
        .map(|e| Block {
            blocked: e.before,
            done: e.after,
            part: e.part.clone(),
            relation: BlockRelation::BlockedBy,
            loc: e.loc.clone(),
        })
        .collect();
    for m in &pi.motions {
        for (j, &later) in m.members.iter().enumerate() {
            if pos[later].is_none() {
                continue;
            }
            for &earlier in m.members[..j].iter().filter(|&&e| pos[e].is_none()) {
                blocks.push(Block {
                    blocked: earlier,
                    done: later,
                    part: motion_part(ctx, earlier),
                    relation: BlockRelation::SameMotion,
                    loc: ctx.p.same_motion[m.group].loc.clone(),
                });
            }
        }
    }
    blocks.sort_by_key(|b| {
        (
            b.blocked,
            pos[b.done],
            b.relation == BlockRelation::SameMotion,
        )
    });
    blocks.dedup_by(|a, b| a.blocked == b.blocked && a.done == b.done && a.part == b.part);
    blocks
}

/// The part an earlier motion member joins to the fastener (its second part).
fn motion_part(ctx: &Ctx, a: usize) -> String {
    let parts = &ctx.p.attachments[a].parts;
    parts.get(1).unwrap_or(&parts[0]).clone()
}

fn public(ctx: &Ctx, b: &Block) -> Blocking {
    let att = &ctx.p.attachments;
    Blocking {
        blocked: att[b.blocked].id.clone(),
        done: att[b.done].id.clone(),
        done_reversible: att[b.done].reversible,
        part: b.part.clone(),
        relation: b.relation,
        loc: b.loc.clone(),
    }
}

/// The repair: what to undo (in undo order), what to re-ground (file order), and the
/// contingency facts.
struct Repair {
    undo: Vec<usize>,
    reground: Vec<usize>,
    contingency: Contingency,
}

fn classify(ctx: &Ctx, blocks: &[Block], pos: &[Option<usize>]) -> Result<Repair, PlanError> {
    let att = &ctx.p.attachments;
    let mut undo: Vec<usize> = Vec::new();
    let mut reground: Vec<usize> = Vec::new();
    let mut stuck: Vec<Blocking> = Vec::new();
    let mut decisive: Vec<usize> = Vec::new();
    for group in blocks.chunk_by(|a, b| a.blocked == b.blocked) {
        let b = group[0].blocked;
        let (irreversible, reversible): (Vec<&Block>, Vec<&Block>) =
            group.iter().partition(|x| !att[x.done].reversible);
        if irreversible.is_empty() {
            undo.extend(group.iter().map(|x| x.done));
            decisive.extend(group.iter().map(|x| x.done));
            continue;
        }
        let liftable = att[b].alternative_approach.is_some()
            && irreversible
                .iter()
                .all(|x| x.relation == BlockRelation::BlockedBy);
        if !liftable {
            stuck.extend(irreversible.iter().map(|x| public(ctx, x)));
            continue;
        }
        reground.push(b);
        decisive.extend(irreversible.iter().map(|x| x.done));
        let same_motion = reversible
            .iter()
            .filter(|x| x.relation == BlockRelation::SameMotion);
        undo.extend(same_motion.map(|x| x.done));
    }
    if !stuck.is_empty() {
        return Err(PlanError::NoPlan { blocks: stuck });
    }
    undo.sort_by_key(|&a| std::cmp::Reverse(pos[a]));
    undo.dedup();
    let contingency = contingency(ctx, blocks, pos, &undo, &reground, &decisive);
    Ok(Repair {
        undo,
        reground,
        contingency,
    })
}

fn contingency(
    ctx: &Ctx,
    blocks: &[Block],
    pos: &[Option<usize>],
    undo: &[usize],
    reground: &[usize],
    decisive: &[usize],
) -> Contingency {
    let att = &ctx.p.attachments;
    let id = |a: &usize| att[*a].id.clone();
    let higher = !reground.is_empty();
    let first = *decisive
        .iter()
        .min_by_key(|&&a| pos[a])
        .unwrap_or(&blocks[0].done);
    let mut blocked: Vec<usize> = blocks.iter().map(|b| b.blocked).collect();
    blocked.dedup();
    let regrounded: Vec<Regrounding> = reground
        .iter()
        .filter_map(|&a| {
            att[a].alternative_approach.map(|to| Regrounding {
                attachment: att[a].id.clone(),
                from: att[a].approach,
                to,
            })
        })
        .collect();
    let reason = reason_text(ctx, blocks, first, undo, &regrounded);
    Contingency {
        level: "mission",
        order: if higher {
            ContingencyOrder::Higher
        } else {
            ContingencyOrder::First
        },
        axis: if higher {
            KnowledgeAxis::Grounding
        } else {
            KnowledgeAxis::Procedural
        },
        reason,
        done_attachment: id(&first),
        blocked_attachments: blocked.iter().map(id).collect(),
        blocks: blocks.iter().map(|b| public(ctx, b)).collect(),
        undone: undo.iter().map(id).collect(),
        regrounded,
    }
}

fn reason_text(
    ctx: &Ctx,
    blocks: &[Block],
    first: usize,
    undo: &[usize],
    regrounded: &[Regrounding],
) -> String {
    let att = &ctx.p.attachments;
    let why: Vec<String> = blocks
        .iter()
        .map(|b| match b.relation {
            BlockRelation::BlockedBy => format!(
                "`{}` is blocked by `{}` (written at {}), which done `{}` involves",
                att[b.blocked].id, b.part, b.loc, att[b.done].id
            ),
            BlockRelation::SameMotion => format!(
                "`{}` was done before `{}` of the same motion (group at {}), so `{}` can no longer be brought into place",
                att[b.done].id, att[b.blocked].id, b.loc, b.part
            ),
        })
        .collect();
    let mut s = format!("done `{}` breaks pi: {}", att[first].id, why.join("; "));
    if !undo.is_empty() {
        let undos: Vec<String> = undo
            .iter()
            .map(|&a| {
                let how = att[a].undo.as_deref().unwrap_or("reversing");
                format!("`{}` ({how})", att[a].id)
            })
            .collect();
        s.push_str(&format!("; undo {}", undos.join(", ")));
    }
    if regrounded.is_empty() {
        s.push_str("; then continue pi");
    } else {
        let kind = att[first].kind.as_deref().unwrap_or("attachment");
        let re: Vec<String> = regrounded
            .iter()
            .map(|r| format!("`{}` from {}", r.attachment, direction_label(r.to)))
            .collect();
        s.push_str(&format!(
            "; `{}` ({kind}) is irreversible, so pi cannot be regained: re-ground {} and follow pi-hat",
            att[first].id,
            re.join(", ")
        ));
    }
    s
}

/// pi with the done steps marked.
fn continue_pi(ctx: &Ctx, pi: StepGraph, pos: &[Option<usize>]) -> MissionPlan {
    let mut laid = order::lay_out(pi);
    for spec in laid.specs.iter_mut() {
        spec.done_atts = spec
            .atts
            .iter()
            .copied()
            .filter(|&a| pos[a].is_some())
            .collect();
        spec.done = spec.kind == StepKind::Attach && spec.done_atts.len() == spec.atts.len();
        if spec.done {
            spec.done_atts.clear();
        }
    }
    let placements: Vec<(usize, usize)> = laid
        .edges
        .iter()
        .filter(|e| e.why == Why::Placement)
        .map(|e| (e.from, e.to))
        .collect();
    for (place, step) in placements {
        let s = &laid.specs[step];
        laid.specs[place].done = s.done || !s.done_atts.is_empty();
    }
    order::to_plan(ctx, laid, None)
}

/// The executed steps, the undo steps, then the plan of what remains.
fn repaired(
    ctx: &Ctx,
    pi: &StepGraph,
    done: &[usize],
    repair: Repair,
) -> Result<MissionPlan, PlanError> {
    let n = ctx.att_count();
    let mut made = vec![false; n];
    for &a in done {
        made[a] = true;
    }
    for &a in &repair.undo {
        made[a] = false;
    }
    let mut regrounded = vec![false; n];
    for &a in &repair.reground {
        regrounded[a] = true;
    }
    let scope = Scope {
        active: made.iter().map(|m| !m).collect(),
        regrounded,
        made: done.iter().copied().filter(|&a| made[a]).collect(),
    };
    let rest = order::lay_out(build::build(ctx, &scope)?);
    let mut pre = history(pi, done);
    pre.extend(repair.undo.iter().map(|&a| Spec {
        kind: StepKind::Undo,
        atts: smallvec::smallvec![a],
        parts: Vec::new(),
        done: false,
        done_atts: Vec::new(),
    }));
    Ok(order::to_plan(
        ctx,
        compose(pre, rest),
        Some(repair.contingency),
    ))
}

/// The done attachments as steps: consecutive ones of one pi step form one step.
fn history(pi: &StepGraph, done: &[usize]) -> Vec<Spec> {
    let mut node_of = std::collections::HashMap::new();
    for (i, node) in pi.nodes.iter().enumerate() {
        for &a in &node.atts {
            node_of.insert(a, i);
        }
    }
    let mut specs: Vec<(usize, Spec)> = Vec::new();
    for &a in done {
        let node = node_of[&a];
        match specs.last_mut() {
            Some((last, spec)) if *last == node => spec.atts.push(a),
            _ => specs.push((
                node,
                Spec {
                    kind: StepKind::Attach,
                    atts: smallvec::smallvec![a],
                    parts: Vec::new(),
                    done: true,
                    done_atts: Vec::new(),
                },
            )),
        }
    }
    specs
        .into_iter()
        .map(|(_, mut s)| {
            s.atts.sort_unstable();
            s
        })
        .collect()
}

/// Chains the `pre` steps (each its own level) before the plan `rest`.
fn compose(pre: Vec<Spec>, rest: Laid) -> Laid {
    let k = pre.len();
    let why = |s: &Spec| {
        if s.kind == StepKind::Undo {
            Why::Undo
        } else {
            Why::Executed
        }
    };
    let edge = |from, to, why| Edge { from, to, why };
    let mut edges: Vec<Edge> = (1..k).map(|i| edge(i - 1, i, why(&pre[i - 1]))).collect();
    if let Some(last) = pre.last() {
        let first_level = rest.levels.first().cloned().unwrap_or_default();
        edges.extend(first_level.iter().map(|&s| edge(k - 1, s + k, why(last))));
    }
    edges.extend(rest.edges.iter().map(|e| edge(e.from + k, e.to + k, e.why)));
    let mut levels: Vec<Vec<usize>> = (0..k).map(|i| vec![i]).collect();
    levels.extend(
        rest.levels
            .into_iter()
            .map(|l| l.into_iter().map(|s| s + k).collect()),
    );
    let mut specs = pre;
    specs.extend(rest.specs);
    Laid {
        specs,
        levels,
        edges,
        precs: rest.precs,
    }
}
