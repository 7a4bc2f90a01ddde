//! Integrator backstepping after a nonregular triangulating feedback.
//!
//! - [`triangular`]: the backstepping paper's Theorem 1 for any plant of the class (6)-(7)
//!   under Assumption 1 with $m \ge n$: the feedback (10), (17)-(19), the chain
//!   (20), and an exponentially stabilizing backstepping law on it with its
//!   Lyapunov function (`triangular-backstepping`);
//! - [`flexjoint2`]: the 2-link flexible-joint robot of the backstepping paper, section 4:
//!   the partial feedback (24), the triangulating feedback (29)-(30) and (32)
//!   (corrected), the chain (31)/(33) (corrected), and an exponentially
//!   stabilizing backstepping law for the chain with its Lyapunov function
//!   (`backstepping`).

pub mod design;
pub mod flexjoint2;
pub mod triangular;
