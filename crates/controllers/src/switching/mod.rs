//! Logic-based switching controllers: pure functions of (t, x, mode), with
//! guards whose located crossings switch the mode.

pub mod chained;
