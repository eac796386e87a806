//! The HTN task planner (SHOP-style), its domain and the plan validator.

pub mod plan;
