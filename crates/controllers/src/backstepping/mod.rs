//! Integrator backstepping after a nonregular triangulating feedback.
//!
//! - [`flexjoint2`]: the 2-link flexible-joint robot of seed 002, section 4:
//!   the partial feedback (24), the triangulating feedback (29)-(30) and (32)
//!   (corrected), the chain (31)/(33) (corrected), and an exponentially
//!   stabilizing backstepping law for the chain with its Lyapunov function
//!   (`backstepping`).

pub mod flexjoint2;
