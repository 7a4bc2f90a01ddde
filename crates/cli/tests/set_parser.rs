//! Property tests of `--set KEY=VALUE` ([`nrfl_cli::scenario::apply_override`]):
//! a value written as TOML lands, unchanged, at its dotted path and nowhere
//! else; any text at all is either applied or refused with a one-line error,
//! never a panic.

use nrfl_cli::scenario::apply_override;
use proptest::prelude::*;
use toml::{Table, Value};

/// Scenario-like keys: lower-case words, 1 to 8 levels (the parser's limit).
fn key() -> impl Strategy<Value = Vec<String>> {
    proptest::collection::vec("[a-z][a-z0-9_]{0,6}", 1..=8)
}

/// TOML values a scenario holds: finite floats (any bit pattern that is
/// finite), integers, booleans, strings, arrays of numbers and nested arrays.
fn value() -> impl Strategy<Value = Value> {
    let finite = any::<u64>().prop_map(f64::from_bits).prop_filter("finite", |v| v.is_finite());
    let leaf = prop_oneof![
        finite.prop_map(Value::Float),
        any::<i64>().prop_map(Value::Integer),
        any::<bool>().prop_map(Value::Boolean),
        "[a-zA-Z0-9 ._-]{0,12}".prop_map(Value::String),
    ];
    leaf.prop_recursive(2, 16, 6, |inner| proptest::collection::vec(inner, 0..6).prop_map(Value::Array))
}

/// The value at a dotted path.
fn get<'a>(t: &'a Table, path: &[String]) -> Option<&'a Value> {
    let (last, tables) = path.split_last()?;
    let mut cur = t;
    for p in tables {
        cur = cur.get(p)?.as_table()?;
    }
    cur.get(last)
}

/// Equality with floats compared by bits (so -0.0 is not 0.0).
fn same(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Float(x), Value::Float(y)) => x.to_bits() == y.to_bits(),
        (Value::Array(x), Value::Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(a, b)| same(a, b)),
        _ => a == b,
    }
}

fn base() -> Table {
    "[plant]\ntype = \"ppr\"\nd3 = 1.0\n[controller]\ntype = \"chained-switching\"\nlambda = 1.5\n[sim]\nt_end = 60.0\n".parse().unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    /// `--set a.b.c=<TOML of v>` puts exactly v at a.b.c and changes nothing else.
    #[test]
    fn a_value_lands_at_its_path(path in key(), v in value()) {
        let mut t = base();
        // a path through an existing non-table (plant.d3.x) is refused: tested below
        prop_assume!(path.len() < 2 || get(&t, &path[..1]).is_none_or(|v| v.is_table()));
        prop_assume!(path.len() < 3 || get(&t, &path[..2]).is_none_or(|v| v.is_table()));
        let text = format!("{}={}", path.join("."), v);
        apply_override(&mut t, &text).unwrap();
        let got = get(&t, &path).expect("the key exists after --set");
        prop_assert!(same(got, &v), "--set {} gave {}", text, got);
        // every other key of the base scenario is untouched
        let dotted = path.join(".");
        for (key, old) in [("plant.d3", 1.0), ("controller.lambda", 1.5), ("sim.t_end", 60.0)] {
            if dotted != key && !key.starts_with(&format!("{dotted}.")) {
                let parts: Vec<String> = key.split('.').map(String::from).collect();
                prop_assert_eq!(get(&t, &parts).and_then(Value::as_float), Some(old));
            }
        }
        // applying it again changes nothing
        let once = t.clone();
        apply_override(&mut t, &text).unwrap();
        prop_assert_eq!(t, once);
    }

    /// Any text whatever: applied or refused with one line, never a panic; a
    /// refusal leaves the table unchanged.
    #[test]
    fn any_text_is_applied_or_refused_in_one_line(text in "(?s).{0,60}", dots in "[a-z.=\\[\\]\"0-9e+-]{0,40}") {
        for s in [text, dots] {
            let mut t = base();
            match apply_override(&mut t, &s) {
                Ok(()) => {}
                Err(e) => {
                    let m = format!("{e:#}");
                    prop_assert!(m.starts_with("--set"), "`{}`: {}", s, m);
                    prop_assert_eq!(t, base(), "a refused --set changed the table");
                }
            }
        }
    }
}

/// A path through a value that is not a table is refused, naming the value's key.
#[test]
fn a_path_through_a_number_is_refused() {
    let mut t = base();
    let e = apply_override(&mut t, "plant.d3.x=1").unwrap_err().to_string();
    assert!(e.contains("`plant.d3` is not a table"), "{e}");
    // numbers beyond f64 are refused, not turned into infinity
    let e = apply_override(&mut t, "controller.lambda=1e400").unwrap_err().to_string();
    assert!(e.contains("out of the f64 range"), "{e}");
    assert_eq!(t, base());
}
