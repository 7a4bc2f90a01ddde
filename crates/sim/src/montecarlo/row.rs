//! One sample's result ([`Row`]) and how it ended ([`Verdict`]), with the CSV
//! form `nrfl sweep` writes.

use serde::{Deserialize, Serialize};

use crate::run::{Outcome, RunSummary, SimError};

/// How a sample ended: a run's [`Outcome`] without its payload, or `Invalid`
/// when the sample could not be run (its case could not be built or its start
/// is not admissible).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Converged,
    Singular,
    Horizon,
    StepLimit,
    LeftDomain,
    NonFinite,
    SwitchLimit,
    Chattering,
    SolverFailure,
    InputLimit,
    Invalid,
}

impl Verdict {
    pub const ALL: [Verdict; 11] = [
        Verdict::Converged,
        Verdict::Singular,
        Verdict::Horizon,
        Verdict::StepLimit,
        Verdict::LeftDomain,
        Verdict::NonFinite,
        Verdict::SwitchLimit,
        Verdict::Chattering,
        Verdict::SolverFailure,
        Verdict::InputLimit,
        Verdict::Invalid,
    ];

    pub fn of(outcome: &Outcome) -> Verdict {
        match outcome {
            Outcome::Converged => Verdict::Converged,
            Outcome::Singular { .. } => Verdict::Singular,
            Outcome::Horizon => Verdict::Horizon,
            Outcome::StepLimit => Verdict::StepLimit,
            Outcome::LeftDomain => Verdict::LeftDomain,
            Outcome::NonFinite => Verdict::NonFinite,
            Outcome::SwitchLimit => Verdict::SwitchLimit,
            Outcome::Chattering => Verdict::Chattering,
            Outcome::SolverFailure { .. } => Verdict::SolverFailure,
            Outcome::InputLimit => Verdict::InputLimit,
        }
    }

    /// The CSV name (`converged`, `left_domain`, ...), as [`Outcome::name`].
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Converged => "converged",
            Verdict::Singular => "singular",
            Verdict::Horizon => "horizon",
            Verdict::StepLimit => "step_limit",
            Verdict::LeftDomain => "left_domain",
            Verdict::NonFinite => "non_finite",
            Verdict::SwitchLimit => "switch_limit",
            Verdict::Chattering => "chattering",
            Verdict::SolverFailure => "solver_failure",
            Verdict::InputLimit => "input_limit",
            Verdict::Invalid => "invalid",
        }
    }

    pub fn parse(name: &str) -> Option<Verdict> {
        Verdict::ALL.into_iter().find(|v| v.name() == name)
    }

    /// The sample reached the equilibrium.
    pub fn is_success(self) -> bool {
        self == Verdict::Converged
    }

    /// The run ended without a verdict on stability (horizon or step budget).
    pub fn is_inconclusive(self) -> bool {
        matches!(self, Verdict::Horizon | Verdict::StepLimit)
    }
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One sample's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    pub index: u64,
    /// The varied values, in the order of the space's axes.
    pub values: Vec<f64>,
    pub verdict: Verdict,
    pub t_final: f64,
    pub max_abs_input: f64,
    pub switches: usize,
    /// $\lVert x - x_e\rVert_2$ at the end (NaN for an invalid sample).
    pub final_norm: f64,
    pub rhs_evals: u64,
    /// Membership of the start in the controller's certified sets
    /// ([`nrfl_core::Certificate`]), in the order of the sweep's set names;
    /// empty when the controller has none.
    pub certified: Vec<bool>,
}

impl Row {
    /// A sample that could not be run.
    pub fn invalid(index: u64, values: Vec<f64>) -> Row {
        Row {
            index,
            values,
            verdict: Verdict::Invalid,
            t_final: 0.0,
            max_abs_input: 0.0,
            switches: 0,
            final_norm: f64::NAN,
            rhs_evals: 0,
            certified: Vec::new(),
        }
    }

    /// The row of a finished (or refused) run.
    pub(crate) fn from_run(index: u64, values: Vec<f64>, x0: &[f64], certified: Vec<bool>, result: Result<RunSummary, SimError>) -> Row {
        let mut row = Row::invalid(index, values);
        row.certified = certified;
        match result {
            Ok(r) => {
                row.verdict = Verdict::of(&r.outcome);
                row.t_final = r.t_final;
                row.max_abs_input = r.max_abs_input;
                row.switches = r.switches;
                row.final_norm = r.final_norm;
                row.rhs_evals = r.n_rhs;
            }
            // A start on the singular surface has reached it at t = 0.
            Err(SimError::InitialSingular { .. }) => {
                row.verdict = Verdict::Singular;
                row.final_norm = x0.iter().map(|v| v * v).sum::<f64>().sqrt();
            }
            // a start beyond the domain limit has left it at t = 0
            Err(SimError::OutsideDomain { .. }) => {
                row.verdict = Verdict::LeftDomain;
                row.final_norm = x0.iter().map(|v| v * v).sum::<f64>().sqrt();
            }
            Err(_) => row.verdict = Verdict::Invalid,
        }
        row
    }
}

/// The CSV header: `index`, the axes, the result columns, `in_<set>` per certified set.
pub(crate) fn header(axes: &[String], sets: &[String]) -> String {
    let mut h = vec!["index".to_string()];
    h.extend(axes.iter().cloned());
    h.extend(["outcome", "t_final", "max_abs_input", "switches", "final_norm", "rhs_evals"].map(String::from));
    h.extend(sets.iter().map(|s| format!("in_{}", s.to_lowercase())));
    h.join(",")
}

/// A number for the CSV: shortest round-trip digits (the file reads back bit
/// for bit), empty where it is undefined (e.g. `final_norm` of an invalid sample).
fn num(v: f64) -> String {
    if v.is_finite() { format!("{v}") } else { String::new() }
}

/// A row as one CSV line.
pub(crate) fn line(r: &Row, n_sets: usize) -> String {
    let mut f = vec![r.index.to_string()];
    f.extend(r.values.iter().map(|&v| num(v)));
    f.push(r.verdict.name().to_string());
    f.extend([num(r.t_final), num(r.max_abs_input), r.switches.to_string(), num(r.final_norm), r.rhs_evals.to_string()]);
    for k in 0..n_sets {
        f.push(r.certified.get(k).map(|b| b.to_string()).unwrap_or_default());
    }
    f.join(",")
}

/// Parses a CSV line written by [`line`] with `d` axes and `n_sets` set columns.
pub(crate) fn parse_line(line: &str, d: usize, n_sets: usize) -> Option<Row> {
    let f: Vec<&str> = line.split(',').collect();
    if f.len() != 1 + d + 6 + n_sets {
        return None;
    }
    // [`line`] writes finite numbers only (undefined ones empty): `inf` or `NaN` text is corrupt
    let num = |s: &str| if s.is_empty() { Some(f64::NAN) } else { s.parse::<f64>().ok().filter(|v| v.is_finite()) };
    let values: Option<Vec<f64>> = f[1..=d].iter().map(|s| num(s)).collect();
    // all empty: a row without certificate (an invalid sample); else every entry a bool
    let certified: Option<Vec<bool>> = if f[7 + d..].iter().all(|s| s.is_empty()) {
        Some(Vec::new())
    } else {
        f[7 + d..].iter().map(|s| s.parse::<bool>().ok()).collect()
    };
    Some(Row {
        index: f[0].parse().ok()?,
        values: values?,
        verdict: Verdict::parse(f[1 + d])?,
        t_final: num(f[2 + d])?,
        max_abs_input: num(f[3 + d])?,
        switches: f[4 + d].parse().ok()?,
        final_norm: num(f[5 + d])?,
        rhs_evals: f[6 + d].parse().ok()?,
        certified: certified?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Any f64 bit pattern: normals, subnormals, ±0, ±inf, NaNs.
    fn any_f64() -> impl Strategy<Value = f64> {
        any::<u64>().prop_map(f64::from_bits)
    }

    fn any_row(d: usize, n_sets: usize) -> impl Strategy<Value = Row> {
        (
            any::<u64>(),
            proptest::collection::vec(any_f64(), d),
            0..Verdict::ALL.len(),
            (any_f64(), any_f64(), any::<usize>(), any_f64(), any::<u64>()),
            proptest::option::of(proptest::collection::vec(any::<bool>(), n_sets)),
        )
            .prop_map(|(index, values, v, (t_final, max_abs_input, switches, final_norm, rhs_evals), certified)| Row {
                index,
                values,
                verdict: Verdict::ALL[v],
                t_final,
                max_abs_input,
                switches,
                final_norm,
                rhs_evals,
                certified: certified.unwrap_or_default(),
            })
    }

    /// Bitwise equality, with every non-finite value read back as NaN (written empty).
    fn same(a: f64, b: f64) -> bool {
        if a.is_finite() { a.to_bits() == b.to_bits() } else { b.is_nan() }
    }

    proptest! {
        /// Every row written reads back: finite numbers bit for bit (shortest
        /// round-trip digits), undefined ones as NaN, counts and sets exactly.
        #[test]
        fn a_written_row_reads_back((d, n_sets, row) in (0usize..5, 0usize..4).prop_flat_map(|(d, k)| (Just(d), Just(k), any_row(d, k)))) {
            let text = line(&row, n_sets);
            let back = parse_line(&text, d, n_sets).expect("a written line parses");
            prop_assert_eq!(back.index, row.index);
            prop_assert_eq!(back.verdict, row.verdict);
            prop_assert_eq!((back.switches, back.rhs_evals), (row.switches, row.rhs_evals));
            prop_assert_eq!(&back.certified, &row.certified);
            for (a, b) in row.values.iter().zip(&back.values) {
                prop_assert!(same(*a, *b), "{} read as {}", a, b);
            }
            for (a, b) in [(row.t_final, back.t_final), (row.max_abs_input, back.max_abs_input), (row.final_norm, back.final_norm)] {
                prop_assert!(same(a, b), "{} read as {}", a, b);
            }
            // what was read writes the same line again
            prop_assert_eq!(line(&back, n_sets), text);
        }

        /// A damaged line (a byte changed, dropped or inserted) never panics
        /// the reader, and what it accepts is a line the writer could have
        /// written: the damage is either refused or is itself a valid row.
        #[test]
        fn a_damaged_line_is_refused_or_valid(
            row in any_row(2, 2),
            at in any::<prop::sample::Index>(),
            byte in prop::sample::select(b"0123456789.,-+eEinfaNtrulsx \t".to_vec()),
            how in 0u8..3,
        ) {
            let mut bytes = line(&row, 2).into_bytes();
            let i = at.index(bytes.len() + 1);
            match how {
                0 if i < bytes.len() => bytes[i] = byte,
                1 if i < bytes.len() => { bytes.remove(i); }
                _ => bytes.insert(i, byte),
            }
            let damaged = String::from_utf8(bytes).unwrap();
            if let Some(back) = parse_line(&damaged, 2, 2) {
                // a valid row: every number finite or undefined, and it writes back to a parseable line
                prop_assert!(back.values.iter().chain([&back.t_final, &back.max_abs_input, &back.final_norm]).all(|v| v.is_finite() || v.is_nan()));
                prop_assert!(back.certified.is_empty() || back.certified.len() == 2);
                prop_assert!(parse_line(&line(&back, 2), 2, 2).is_some());
            }
        }
    }

    #[test]
    fn non_finite_text_and_partial_sets_are_corrupt() {
        let row = Row { certified: vec![true, false], ..Row::invalid(3, vec![1.0, 2.0]) };
        let good = line(&row, 2);
        assert!(parse_line(&good, 2, 2).is_some());
        for bad in
            [good.replacen("1,2", "inf,2", 1), good.replacen("1,2", "NaN,2", 1), good.replace("true", "tru"), good.replace("true", "")]
        {
            assert!(parse_line(&bad, 2, 2).is_none(), "accepted `{bad}`");
        }
    }
}
