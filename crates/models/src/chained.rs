//! Chained systems of the chained-form paper.
//!
//! The high-order single chained system (the special case of (14) listed in
//! section 2):
//! $$y_1^{(r_1)} = u_1,\quad y_2^{(r_2)} = u_2,\quad y_i^{(r_i)} = y_{i-1} u_1,\ i = 3..l.$$
//! With $r = (2, 2, 2)$ it is the second-order chained system (1), whose state
//! space form is (16) with $x = [y_1, \dot y_1, y_2, \dot y_2, y_3, \dot y_3]$.

use nrfl_core::{Dims, Dynamics, Error, Plant, Scalar};
use serde::{Deserialize, Serialize};

/// The chained system with chain orders `orders` = $(r_1, \dots, r_l)$, $l \ge 3$.
///
/// State: the chains one after another, $x^i = [y_i, \dots, y_i^{(r_i - 1)}]$,
/// named `x1..xn`. Inputs `u1`, `u2`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Chained {
    /// Chain orders $r_i \ge 1$; default `[2, 2, 2]`, the system (16).
    #[serde(default = "Chained::default_orders")]
    pub orders: Vec<usize>,
}

impl Default for Chained {
    fn default() -> Self {
        Chained { orders: Self::default_orders() }
    }
}

impl Chained {
    fn default_orders() -> Vec<usize> {
        vec![2, 2, 2]
    }

    /// The second-order chained system (16).
    pub fn second_order() -> Self {
        Self::default()
    }

    /// Index in $x$ of $y_i^{(k)}$ (chains numbered from 0).
    pub fn index(&self, chain: usize, derivative: usize) -> usize {
        self.orders[..chain].iter().sum::<usize>() + derivative
    }

    /// Number of chains $l$.
    pub fn n_chains(&self) -> usize {
        self.orders.len()
    }
}

impl Dims for Chained {
    fn n_states(&self) -> usize {
        self.orders.iter().sum()
    }
    fn n_inputs(&self) -> usize {
        2
    }
}

impl<S: Scalar> Dynamics<S> for Chained {
    /// (`inline(always)`: into the AVX2 build of its lanes, `Vectorized`.)
    #[inline(always)]
    fn xdot(&self, _t: f64, x: &[S], u: &[S], out: &mut [S]) {
        if let ([2, 2, 2], [x1, x2, x3, x4, x5, x6], [u1, u2], [o1, o2, o3, o4, o5, o6]) = (&self.orders[..], x, u, &mut *out) {
            // (16) written out: the Monte Carlo hot path
            let _ = (x1, x5);
            (*o1, *o2, *o3, *o4, *o5, *o6) = (*x2, *u1, *x4, *u2, *x6, *x3 * *u1);
            return;
        }
        let (mut start, mut prev_start) = (0, 0);
        for (i, &r) in self.orders.iter().enumerate() {
            for k in 0..r - 1 {
                out[start + k] = x[start + k + 1];
            }
            out[start + r - 1] = match i {
                0 => u[0],
                1 => u[1],
                _ => x[prev_start] * u[0],
            };
            prev_start = start;
            start += r;
        }
    }
}

#[typetag::serde(name = "chained")]
impl Plant for Chained {
    fn state_names(&self) -> Vec<String> {
        (1..=self.n_states()).map(|i| format!("x{i}")).collect()
    }
    fn input_names(&self) -> Vec<String> {
        vec!["u1".into(), "u2".into()]
    }
    /// (14)/(16) are branch-free polynomial code: batchable.
    fn on_lanes(&self) -> Option<&dyn Dynamics<nrfl_core::Batch>> {
        Some(nrfl_core::Vectorized::of(self))
    }
    /// The same generic code, traced once per model (a parameter sweep's lanes).
    fn on_symbols(&self) -> Option<&dyn nrfl_core::Dynamics<nrfl_core::Sym>> {
        Some(self)
    }
    fn chained_orders(&self) -> Option<Vec<usize>> {
        Some(self.orders.clone())
    }
    fn validate(&self) -> Result<(), Error> {
        if self.orders.len() < 3 {
            return Err(Error::invalid(
                "plant.orders",
                format!("{:?}", self.orders),
                "a chained system needs at least 3 chains (l >= 3), e.g. [2, 2, 2]",
            ));
        }
        if let Some(i) = self.orders.iter().position(|&r| r == 0) {
            return Err(Error::invalid(format!("plant.orders[{i}]"), 0, "chain orders must be >= 1"));
        }
        if self.n_states() > 16 {
            return Err(Error::invalid(
                "plant.orders",
                format!("{:?}", self.orders),
                "at most 16 states in all (the Lie-derivative engine's order limit)",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// (16) written out by hand against the generic chain.
    #[test]
    fn second_order_chain_is_system_16() {
        let p = Chained::second_order();
        let x = [0.3, -1.0, 2.0, 0.5, -0.7, 1.1];
        let u = [0.9, -0.4];
        let mut out = [0.0; 6];
        p.xdot(0.0, &x, &u, &mut out);
        assert_eq!(out, [x[1], u[0], x[3], u[1], x[5], x[2] * u[0]]);
    }

    #[test]
    fn high_order_chain_feeds_previous_chain_output() {
        let p = Chained { orders: vec![1, 2, 3, 1] };
        assert_eq!(p.n_states(), 7);
        let x: Vec<f64> = (0..7).map(|i| i as f64 + 1.0).collect();
        let u = [2.0, 3.0];
        let mut out = vec![0.0; 7];
        p.xdot(0.0, &x, &u, &mut out);
        // y1' = u1; y2'' = u2; y3''' = y2 u1; y4' = y3 u1
        assert_eq!(out, vec![2.0, x[2], 3.0, x[4], x[5], x[1] * 2.0, x[3] * 2.0]);
        assert!(p.validate().is_ok());
        assert!(Chained { orders: vec![2, 2] }.validate().is_err());
        assert!(Chained { orders: vec![2, 0, 2] }.validate().is_err());
    }
}
