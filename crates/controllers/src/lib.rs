//! # nrfl-controllers
//!
//! Controller families, each with the same layout: the law (generic over the
//! scalar where it can be), its scenario spec (typetag name in brackets), and
//! its certificates.
//! - [`backstepping`]: integrator backstepping after a triangulating feedback
//!   (`backstepping`, the backstepping paper's flexible-joint robot);
//! - [`linearizing`]: nonregular feedback linearization (`chained-linearizing`,
//!   `chained-high-order`);
//! - [`switching`]: logic-based switching into the set D (`chained-switching`);
//! - [`certificates`]: the sets D and W of the chained-form paper;
//! - [`via_form`]: driving a plant through its normal form (PPR robot);
//! - [`compiled`]: laws traced once to a register tape, run on `f64` and on SIMD lanes.

pub mod backstepping;
pub mod certificates;
pub mod checks;
pub mod compiled;
pub mod linearizing;
pub mod switching;
pub mod via_form;
