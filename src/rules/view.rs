//! Reading a [`Model`]'s binary facts (triples) by term id, for callers that walk many
//! facts at once (the KB's task facts): no [`Term`] is cloned and no fact is turned
//! into a `Vec`, as [`Model::facts`] does.
//!
//! A [`TermId`] is only meaningful for the model that gave it; ids order terms by
//! first appearance, not by value.

use super::Origin;
use super::eval::{Model, NO_ORIGIN, Rows};
use super::term::{Pred, Term};

/// A term of one [`Model`], by its interned id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TermId(u32);

/// The facts of one binary predicate of a [`Model`] (base and derived), sorted by
/// (subject id, object id).
#[derive(Clone, Copy)]
pub struct Pairs<'m> {
    /// Packed: the subject's id in the high half, the object's in the low one.
    rows: &'m [u64],
    /// The origin of each row (an index into `all_origins`, or `NO_ORIGIN`).
    origins: &'m [u32],
    all_origins: &'m [Origin],
}

impl<'m> Pairs<'m> {
    /// Every `(subject, object)`, by subject id then object id.
    pub fn iter(&self) -> impl Iterator<Item = (TermId, TermId)> + 'm {
        self.rows
            .iter()
            .map(|&r| (TermId((r >> 32) as u32), TermId(r as u32)))
    }

    /// The objects of `s`, by id (a binary search).
    pub fn objects(&self, s: TermId) -> impl Iterator<Item = TermId> + 'm {
        let lo = self.rows.partition_point(|&r| ((r >> 32) as u32) < s.0);
        let hi = lo + self.rows[lo..].partition_point(|&r| (r >> 32) as u32 == s.0);
        self.rows[lo..hi].iter().map(|&r| TermId(r as u32))
    }

    /// The subjects that have `o` as an object (a scan of every fact).
    pub fn subjects(&self, o: TermId) -> impl Iterator<Item = TermId> + 'm {
        self.rows
            .iter()
            .filter(move |&&r| r as u32 == o.0)
            .map(|&r| TermId((r >> 32) as u32))
    }

    /// Where the base fact `(s, o)` was written; `None` for a derived fact (or one the
    /// model does not have).
    pub fn origin(&self, s: TermId, o: TermId) -> Option<&'m Origin> {
        let i = self
            .rows
            .binary_search(&((u64::from(s.0) << 32) | u64::from(o.0)))
            .ok()?;
        match self.origins[i] {
            NO_ORIGIN => None,
            k => self.all_origins.get(k as usize),
        }
    }
}

impl Model {
    /// The facts of the binary predicate `pred`; empty when the model has none (or
    /// `pred` is not binary).
    pub fn pairs(&self, pred: &Pred) -> Pairs<'_> {
        let (rows, origins) = match self.pred_id(pred) {
            Some(p) if self.tables[p].arity == 2 => match &self.tables[p].rows {
                Rows::Packed(rows) => (&rows[..], &self.tables[p].origins[..]),
                Rows::Wide(_) => unreachable!("binary tables are packed"),
            },
            _ => (&[][..], &[][..]),
        };
        Pairs {
            rows,
            origins,
            all_origins: &self.origins,
        }
    }

    /// The id of `t`, if the model has it.
    pub fn term_id(&self, t: &Term) -> Option<TermId> {
        self.interner.get(t).map(TermId)
    }

    /// The term of an id this model gave.
    pub fn term_of(&self, id: TermId) -> &Term {
        self.interner.term(id.0)
    }
}
