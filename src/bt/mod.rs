//! Behavior trees (in progress).
