//! # nrfl-models
//!
//! Plants. Each is a plain parameter struct (defaults from the paper), its
//! physics written once over a generic scalar, registered with typetag under
//! the scenario name given in brackets:
//! - [`chained::Chained`] (`chained`): the chained systems of the chained-form paper, (16) and (14);
//! - [`ppr::PprRobot`] (`ppr`): the PPR robot of the chained-form paper, (30)-(33);
//! - [`flexjoint::FlexJoint`] (`flexjoint`): the n-link flexible-joint robot of the linearization paper, (17)-(19);
//! - [`flexjoint::FlexJoint2`] (`flexjoint2`): the 2-link robot of the backstepping paper, section 4, Table 1.
//!
//! Model families a user instantiates from their own functions (generic over
//! the scalar, not scenario types):
//! - [`energy::LagrangianPlant`]: a mechanical plant from $T$, $V$, friction
//!   and input map alone, $M$ and $N$ derived by automatic differentiation;
//! - [`cascade::Cascade`]: the second-order cascade of the linearization paper's (4) / the backstepping paper's (6)-(7).

#[doc(hidden)]
pub use nrfl_core as __core;

pub mod cascade;
pub mod chained;
pub mod checks;
pub mod energy;
pub mod flexjoint;
pub mod ppr;

pub use chained::Chained;
pub use flexjoint::{FlexJoint, FlexJoint2};
pub use ppr::PprRobot;

#[cfg(test)]
mod lanes_tests;

#[cfg(test)]
pub(crate) mod test_rng {
    /// Deterministic pseudo-random numbers in [-1, 1] (xorshift64), shared by the unit tests.
    pub(crate) struct Rng(pub(crate) u64);
    impl Rng {
        pub(crate) fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        }
        pub(crate) fn vec(&mut self, n: usize, scale: f64) -> Vec<f64> {
            (0..n).map(|_| scale * self.next()).collect()
        }
    }
}
