//! Nonregular feedback linearizing controllers.
//!
//! - [`chained`]: the second-order chained system (16), seed 001 section 3, (17)-(25);
//! - [`high_order`]: high-order chained systems (14), seed 001 section 4, (28)-(29),
//!   with the coordinates computed by the Lie-derivative engine;
//! - [`cascade`]: seed 000 Theorem 1 / Remark 1 for any cascade (4) in the class;
//! - [`flexjoint`]: the n-link flexible-joint robot, seed 000 section 3, (20)-(27).

pub mod cascade;
pub mod chained;
pub mod flexjoint;
pub mod high_order;
