//! placeholder until the rule engine lands
