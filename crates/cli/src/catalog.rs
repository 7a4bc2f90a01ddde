//! What a scenario may say: every registered plant and controller type, its
//! parameters (with defaults, units and meaning) and the paper equation it
//! implements (`nrfl list`, `nrfl list TYPE`), and a starting scenario for
//! each (`nrfl new TYPE`).
//!
//! Names and defaults come from the types themselves (serde: a table with an
//! unknown key is refused with the list of accepted keys; a key whose removal
//! still deserializes has a default, read back by serializing), so they
//! cannot drift from the code. Units, meanings and equations are written here;
//! a test checks that every registered type and every accepted key of the
//! shipped ones is documented.

use anyhow::{Result, anyhow, bail};

use nrfl_core::{ControllerSpec, Plant};

/// A plant (`[plant]`) or a controller (`[controller]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Plant,
    Controller,
}

impl Kind {
    pub fn table(self) -> &'static str {
        match self {
            Kind::Plant => "plant",
            Kind::Controller => "controller",
        }
    }
}

/// One documented key of a type's table.
#[derive(Clone, Copy)]
pub struct Param {
    pub name: &'static str,
    pub unit: &'static str,
    pub meaning: &'static str,
}

/// The documentation of one shipped type.
pub struct TypeDoc {
    pub kind: Kind,
    pub name: &'static str,
    pub summary: &'static str,
    /// Paper and equations.
    pub source: &'static str,
    pub params: &'static [Param],
    /// A scenario that uses it (what `nrfl new` writes).
    pub example: &'static str,
}

const fn p(name: &'static str, unit: &'static str, meaning: &'static str) -> Param {
    Param { name, unit, meaning }
}

const GE_2001_CHAINED: &str = "Ge, Sun, Lee, Spong, \"Feedback linearization and stabilization of second-order non-holonomic chained systems\", Int. J. Control (2001)";
const GE_2001_NONREGULAR: &str =
    "Ge, Sun, Lee, \"Nonregular feedback linearization for a class of second-order nonlinear systems\", Automatica (2001)";
const SUN_BACKSTEPPING: &str =
    "Sun, Ge, Lee, \"Stabilization of underactuated mechanical systems: a non-regular backstepping approach\", Int. J. Control";

const POLES: Param = p("poles", "1/s", "closed-loop poles as [re, im] pairs (conjugates paired, all re < 0); overrides lambda");

// the linearizing controllers' automatic pole design (nrfl_core::design, docs/pole-design.md)
const DAMPING: Param = p("damping", "-", "automatic design: each pole's decay at least damping |mu| (default 0)");
const MIN_DECAY: Param = p(
    "min_decay",
    "1/s",
    "automatic design: each pole's decay at least this (default 2; with design = \"lqr\": the degree of stability, default 0.5)",
);
const DESIGN: Param =
    p("design", "-", "automatic design: \"spectrum\" (default, poles from the spectrum of X) or \"lqr\" (Bryson weights)");
const ANGLE_SCALE: Param = p("angle_scale", "rad", "design = \"lqr\": an angle (position) of this size costs 1 (default 1)");
const RATE_SCALE: Param = p("rate_scale", "rad/s", "design = \"lqr\": a rate of this size costs 1 (default 1)");
const TORQUE_SCALE: Param = p("torque_scale", "N m", "design = \"lqr\": a motor torque of this size costs 1 (default 1)");

/// The gain keys both linearizing controllers share: all poles at one value, given
/// poles, or one of the two automatic designs with its parameters.
const LINEARIZING_GAINS: [Param; 8] = [
    p("lambda", "1/s", "all 4n poles at -lambda (default: the automatic design)"),
    POLES,
    DESIGN,
    DAMPING,
    MIN_DECAY,
    ANGLE_SCALE,
    RATE_SCALE,
    TORQUE_SCALE,
];

/// `a` then `b`, as one array of length `N` (= `A + B`, checked at compile time).
const fn concat<const A: usize, const B: usize, const N: usize>(a: [Param; A], b: [Param; B]) -> [Param; N] {
    assert!(A + B == N, "concat: N must be A + B");
    let mut out = [a[0]; N];
    let mut i = 0;
    while i < N {
        out[i] = if i < A { a[i] } else { b[i - A] };
        i += 1;
    }
    out
}

// the backstepping design from the plant (nrfl_controllers::backstepping::design)
const OMEGA: Param =
    p("omega", "1/s", "bandwidth: every step's coupling at the equilibrium scaled to omega; default |prod couplings|^(1/2N)");
const GAMMA: Param = p("gamma", "-", "gains c_j = gamma omega (default 2: poles omega(-gamma +- 2i cos(k pi/(2N+1))))");
const REGULATION: Param =
    p("regulation", "-", "\"step\" (default) or \"path\": track a planned path of the chain's first coordinate to rest");
const HORIZON: Param = p("horizon", "s", "duration of the planned path (regulation = \"path\"); default from torque_budget");
const TORQUE_BUDGET: Param =
    p("torque_budget", "N m", "the planned path's shortest horizon whose predicted feedforward fits this (default 200)");

/// The shipped types.
pub static TYPES: &[TypeDoc] = &[
    TypeDoc {
        kind: Kind::Plant,
        name: "ppr",
        summary: "PPR robot: two prismatic joints (q1, q2) and a revolute one (q3), end-effector forces Fx, Fy as inputs",
        source: "section 5, eq. (30), Table 1; its chained form (31)-(33)",
        params: &[
            p("m1", "kg", "mass of link 1"),
            p("m2", "kg", "mass of link 2"),
            p("m3", "kg", "mass of link 3"),
            p("I3", "kg m^2", "central moment of inertia of link 3"),
            p("d3", "m", "distance from joint 3 to the centre of mass of link 3"),
            p("l3", "m", "length of link 3 (the forces act at its end)"),
        ],
        example: include_str!("../../../scenarios/ppr-switching.toml"),
    },
    TypeDoc {
        kind: Kind::Plant,
        name: "chained",
        summary: "chained system of any orders: (16) for [2, 2, 2] (states x1..x6), high-order (28) otherwise",
        source: "eq. (14)-(16), (28)",
        params: &[p("orders", "-", "chain orders r_i >= 1 of the three chains")],
        example: include_str!("../../../scenarios/chained-in-d.toml"),
    },
    TypeDoc {
        kind: Kind::Plant,
        name: "flexjoint",
        summary: "n-link flexible-joint robot with constant link-rotor coupling M2 (states [q1, q2, dq1, dq2], q1 links, q2 motors, torques on the motors)",
        source: "section 3, eq. (17)-(19) and Assumption 4",
        params: &[
            p(
                "links",
                "table",
                "M1(q1): `kind = \"planar-arm\"` with masses [kg], lengths [m], inertias [kg m^2], gravity [m/s^2]; or `kind = \"constant\"` with m1 rows",
            ),
            p("m2", "kg m^2", "M2, constant, strictly upper triangular (rows)"),
            p("m3", "kg m^2", "M3, the motor inertia, symmetric positive definite (rows)"),
            p("stiffness", "N m/rad", "joint stiffnesses k_1..k_n (Ke = diag k); fixes n"),
            p("link_damping", "N m s/rad", "viscous link friction D1 = diag (default none)"),
            p("motor_damping", "N m s/rad", "viscous motor friction D2 = diag (default none)"),
        ],
        example: include_str!("../../../scenarios/flexjoint3-linearizing.toml"),
    },
    TypeDoc {
        kind: Kind::Plant,
        name: "flexjoint2",
        summary: "2-link planar flexible-joint robot, link 1 and rotor 2 coupled (states q1_1, q1_2, q2_1, q2_2 and rates)",
        source: "section 4, eq. (22)-(23), Table 1",
        params: &[
            p("p1", "kg m^2", "inertia parameter p1 of (23)"),
            p("p2", "kg m^2", "inertia parameter p2 of (23)"),
            p("p3", "kg m^2", "inertia parameter p3 of (23)"),
            p("p4", "kg m^2", "the link-rotor coupling m_{1,2} of (23)"),
            p("p5", "kg m^2", "rotor inertia p5 of (23)"),
            p("p6", "kg m^2", "rotor inertia p6 of (23)"),
            p("p7", "N m", "gravity: Gamma_1 = (0, p7 cos q1_2)"),
            p("k1", "N m/rad", "stiffness of joint 1"),
            p("k2", "N m/rad", "stiffness of joint 2"),
        ],
        example: include_str!("../../../scenarios/flexjoint2-backstepping.toml"),
    },
    TypeDoc {
        kind: Kind::Controller,
        name: "chained-linearizing",
        summary: "discontinuous linearizing control of the chained system through phi = x5^(1/3); singular on x5 = 0, certified sets D and W",
        source: "eq. (18)-(26): coordinates (18), linear loop (19), gains (24), control (25), set D from (26)",
        params: &[p("lambda", "1/s", "all six poles at -lambda (the gains (24))"), POLES],
        example: include_str!("../../../scenarios/chained-in-d.toml"),
    },
    TypeDoc {
        kind: Kind::Controller,
        name: "chained-switching",
        summary: "logic-based switching controller: phases that leave x5 = 0 and enter D, then (25) (repaired: smooth phases, located guards, at most 4 switches)",
        source: "eq. (27), Remarks 4-5 (see docs/errata.md for the repairs)",
        params: &[
            p("lambda", "1/s", "poles of (25), all at -lambda"),
            p("omega", "1/s", "rate of the phase PD laws (both poles at -omega); default lambda"),
            p("x3_min", "-", "smallest |c| for x3 in modes 1-2 (keeps u1 = .../x3 bounded)"),
            p("x5_min", "-", "smallest |x5*|: distance from the singular surface when (25) starts"),
            p("eta", "-", "relative tolerance ending each phase (Remark 4's epsilon, dimensionless)"),
            p("d_margin", "-", "margin of D required to switch to (25)"),
            p("eta_zero", "-", "mode 3 drives x3, x4 down to this fraction before mode 4"),
            p("t_place", "s", "duration of mode 4's arc to x*; default 4/lambda"),
        ],
        example: include_str!("../../../scenarios/ppr-switching.toml"),
    },
    TypeDoc {
        kind: Kind::Controller,
        name: "chained-high-order",
        summary: "section 4's design for high-order chained systems, coordinates from the Taylor-mode Lie-derivative engine",
        source: "eq. (28)-(29)",
        params: &[
            p("lambda", "1/s", "all poles at -lambda"),
            POLES,
            p("root", "-", "odd root of the nonregular input phi = y^(1/root); default from the orders"),
        ],
        example: HIGH_ORDER_EXAMPLE,
    },
    TypeDoc {
        kind: Kind::Controller,
        name: "flexjoint-linearizing",
        summary: "global nonregular linearizing controller for the n-link flexible-joint robot (partial feedback (20), u2..un by the backward solution (23), v = -Lz)",
        source: "section 3, eq. (20)-(27)",
        params: &concat::<8, 3, 11>(
            LINEARIZING_GAINS,
            [
                p(
                    "regulation",
                    "-",
                    "\"step\" (default: v = -Lz) or \"path\": track a planned path of h = q1_1 to rest (opt-in: it peaks higher)",
                ),
                p("horizon", "s", "duration of the planned path (regulation = \"path\"); default: least predicted peak torque"),
                p("torque_budget", "N m", "the planned path's shortest horizon whose linearized torque prediction fits this"),
            ],
        ),
        example: include_str!("../../../scenarios/flexjoint3-linearizing.toml"),
    },
    TypeDoc {
        kind: Kind::Controller,
        name: "cascade-linearizing",
        summary: "Theorem 1 for any cascade (4) in the class (flexjoint, flexjoint2): u2..un solved backwards (9), z (11) and u1 (12) by the Lie engine",
        source: "section 2, Theorem 1, Remark 1, eq. (4)-(12)",
        params: &LINEARIZING_GAINS,
        example: include_str!("../../../scenarios/flexjoint2-cascade-linearizing.toml"),
    },
    TypeDoc {
        kind: Kind::Controller,
        name: "backstepping",
        summary: "the 2-link robot's nonregular backstepping as printed (corrected (31)-(32)), Lyapunov function V = sum z_i^2 / 2",
        source: "section 4, eq. (24)-(33)",
        params: &[
            p("c", "1/s", "one gain for all 8 steps of the unit-coupling design (dV/dt = -c sum z_i^2)"),
            p("gains", "1/s", "the 8 gains c1..c8 of the unit-coupling design"),
            OMEGA,
            GAMMA,
            REGULATION,
            HORIZON,
            TORQUE_BUDGET,
        ],
        example: include_str!("../../../scenarios/flexjoint2-backstepping.toml"),
    },
    TypeDoc {
        kind: Kind::Controller,
        name: "triangular-backstepping",
        summary: "Theorem 1's triangulating feedback for the class (6)-(7) with m >= n under Assumption 1, then integrator backstepping on the chain (20)",
        source: "section 3, Theorem 1, eq. (6)-(20)",
        params: &[
            p("c", "1/s", "one gain for all 2(n + m) steps of the unit-coupling design"),
            p("gains", "1/s", "the 2(n + m) gains of the unit-coupling design"),
            p("scaled", "-", "unit-coupling design on the scaled chain (default true)"),
            OMEGA,
            GAMMA,
            REGULATION,
            HORIZON,
            TORQUE_BUDGET,
        ],
        example: include_str!("../../../scenarios/flexjoint2-triangular.toml"),
    },
];

const HIGH_ORDER_EXAMPLE: &str = r#"name = "chained-high-order"
description = "The chained system (16) under section 4's design (29), coordinates by the Lie engine"

[plant]
type = "chained"
orders = [2, 2, 2]

[controller]
type = "chained-high-order"
lambda = 1.0

[initial]
x = [21.0, -6.0, 0.01, 0.0, 1.0, 0.01]

[sim]
t_end = 40.0
"#;

/// The paper a type comes from.
fn paper(doc: &TypeDoc) -> &'static str {
    match doc.name {
        "ppr" | "chained" | "chained-linearizing" | "chained-switching" | "chained-high-order" => GE_2001_CHAINED,
        "flexjoint" | "flexjoint-linearizing" | "cascade-linearizing" => GE_2001_NONREGULAR,
        _ => SUN_BACKSTEPPING,
    }
}

fn deserialize(kind: Kind, table: &toml::Table) -> std::result::Result<toml::Value, String> {
    let v = toml::Value::Table(table.clone());
    let text = |e: toml::de::Error| e.to_string().split_whitespace().collect::<Vec<_>>().join(" ");
    match kind {
        Kind::Plant => {
            let p: Box<dyn Plant> = v.try_into().map_err(text)?;
            toml::Value::try_from(&p).map_err(|e| e.to_string())
        }
        Kind::Controller => {
            let c: Box<dyn ControllerSpec> = v.try_into().map_err(text)?;
            toml::Value::try_from(&c).map_err(|e| e.to_string())
        }
    }
}

/// The backquoted words after "expected" in a serde message (`a`, `b` or `c`).
fn expected_names(msg: &str) -> Vec<String> {
    let Some(list) = msg.split("expected").nth(1) else { return Vec::new() };
    // toml appends the location (` in `type``)
    let list = list.split(" in `").next().unwrap_or(list);
    list.split('`').skip(1).step_by(2).map(String::from).collect()
}

/// The registered type names of a kind (every crate linked in, users' too).
pub fn registered(kind: Kind) -> Vec<String> {
    let mut t = toml::Table::new();
    t.insert("type".into(), toml::Value::String("\u{1}nrfl-no-such-type".into()));
    let mut names = match deserialize(kind, &t) {
        Ok(_) => Vec::new(),
        Err(m) => expected_names(&m),
    };
    names.sort();
    names.dedup();
    names
}

/// The keys a type's table accepts (besides `type`).
pub fn accepted_keys(kind: Kind, name: &str) -> Vec<String> {
    let mut t = toml::Table::new();
    t.insert("type".into(), toml::Value::String(name.into()));
    // sorts first, so serde meets it before any missing field
    t.insert("\u{1}".into(), toml::Value::Integer(0));
    match deserialize(kind, &t) {
        Err(m) if m.contains("unknown field") => expected_names(&m),
        _ => Vec::new(),
    }
}

/// A key's default.
#[derive(Debug, Clone, PartialEq)]
pub enum Default {
    Required,
    /// Optional without a value of its own (the meaning says what then holds).
    Unset,
    Value(toml::Value),
}

impl std::fmt::Display for Default {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Default::Required => f.write_str("required"),
            Default::Unset => f.write_str("-"),
            Default::Value(v) => {
                let s = v.to_string();
                if s.len() > 22 { write!(f, "{}...", &s[..19]) } else { f.write_str(&s) }
            }
        }
    }
}

/// One key of a type's table as `nrfl list TYPE` shows it.
pub struct KeyInfo {
    pub name: String,
    pub default: Default,
    /// The example scenario's value.
    pub example: Option<toml::Value>,
    pub unit: &'static str,
    pub meaning: &'static str,
}

pub fn doc(name: &str) -> Option<&'static TypeDoc> {
    TYPES.iter().find(|d| d.name == name)
}

fn kind_of(name: &str) -> Result<Kind> {
    if let Some(d) = doc(name) {
        return Ok(d.kind);
    }
    for k in [Kind::Plant, Kind::Controller] {
        if registered(k).iter().any(|n| n == name) {
            return Ok(k);
        }
    }
    let all: Vec<String> = registered(Kind::Plant).into_iter().chain(registered(Kind::Controller)).collect();
    bail!("`{name}` is not a registered plant or controller type; the types: {}", all.join(", "))
}

fn example_table(doc: &TypeDoc) -> Result<toml::Table> {
    let t: toml::Table = doc.example.parse().map_err(|e| anyhow!("the example of `{}`: {e}", doc.name))?;
    t.get(doc.kind.table())
        .and_then(|v| v.as_table())
        .cloned()
        .ok_or_else(|| anyhow!("the example of `{}` has no [{}]", doc.name, doc.kind.table()))
}

/// Every key of type `name` with its default (found by removing it from the
/// example table: what still deserializes has one), example value, unit and meaning.
pub fn keys(name: &str) -> Result<(Kind, Vec<KeyInfo>)> {
    let kind = kind_of(name)?;
    let d = doc(name);
    let base = match d {
        Some(d) => example_table(d)?,
        None => toml::Table::from_iter([("type".to_string(), toml::Value::String(name.into()))]),
    };
    let mut out = Vec::new();
    for key in accepted_keys(kind, name) {
        let mut without = base.clone();
        without.remove(&key);
        // valid without it: it has a default, in the serialized form unless it is an unset option
        let default = match deserialize(kind, &without) {
            Err(_) => Default::Required,
            Ok(v) => v.get(&key).cloned().map_or(Default::Unset, Default::Value),
        };
        let param = d.and_then(|d| d.params.iter().find(|p| p.name == key));
        out.push(KeyInfo {
            example: base.get(&key).cloned(),
            default,
            unit: param.map_or("", |p| p.unit),
            meaning: param.map_or("(undocumented)", |p| p.meaning),
            name: key,
        });
    }
    Ok((kind, out))
}

/// `nrfl list`: one line per registered type.
pub fn list_all() -> String {
    let mut s = String::new();
    for kind in [Kind::Plant, Kind::Controller] {
        s.push_str(&format!("{} types ([{}] type = ...):\n", if kind == Kind::Plant { "Plant" } else { "Controller" }, kind.table()));
        for name in registered(kind) {
            let summary = doc(&name).map_or("(registered by a linked crate; no catalog entry)", |d| d.summary);
            s.push_str(&format!("  {name:<24} {summary}\n"));
        }
        s.push('\n');
    }
    s.push_str("`nrfl list TYPE` shows a type's keys, defaults and units; `nrfl new TYPE` writes a scenario that uses it.\n");
    s
}

/// `nrfl list TYPE`.
pub fn describe(name: &str) -> Result<String> {
    let (kind, keys) = keys(name)?;
    let mut s = format!("[{}] type = \"{name}\"\n", kind.table());
    if let Some(d) = doc(name) {
        s.push_str(&format!("  {}\n  {}: {}\n", d.summary, paper(d), d.source));
    }
    s.push_str(&format!("\n  {:<14} {:<12} {:<22} meaning\n", "key", "unit", "default"));
    for k in &keys {
        s.push_str(&format!("  {:<14} {:<12} {:<22} {}\n", k.name, k.unit, k.default.to_string(), k.meaning));
    }
    if keys.is_empty() {
        s.push_str("  (no keys)\n");
    }
    s.push_str(&format!("\n`nrfl new {name}` writes a scenario that uses it.\n"));
    Ok(s)
}

/// `nrfl new TYPE`: a scenario using the type, with its keys listed as comments.
pub fn new_scenario(name: &str) -> Result<String> {
    kind_of(name)?;
    let d = doc(name).ok_or_else(|| {
        anyhow!(
            "`{name}` has no shipped example: write [{}] type = \"{name}\" with the keys `nrfl list {name}` shows",
            kind_of(name).map(|k| k.table()).unwrap_or("plant")
        )
    })?;
    let mut s = format!(
        "# A starting scenario for `{name}` (nrfl new {name}); run it with\n#   nrfl simulate THIS.toml --out traj.csv --summary run.json\n# and `nrfl check THIS.toml`. Keys of [{}] (`nrfl list {name}`):\n",
        d.kind.table()
    );
    for k in keys(name)?.1 {
        let default = &k.default;
        s.push_str(&format!("#   {} ({}; default {default}): {}\n", k.name, if k.unit.is_empty() { "-" } else { k.unit }, k.meaning));
    }
    s.push_str("# Run settings: see README (`[sim]`: t_end, rtol, atol, method, input_limit, ...).\n\n");
    s.push_str(d.example);
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every registered type is documented and every documented type is
    /// registered, with exactly the keys its table accepts.
    #[test]
    fn the_catalog_covers_every_registered_type_and_key() {
        for kind in [Kind::Plant, Kind::Controller] {
            let names = registered(kind);
            assert!(names.len() >= 4, "{kind:?}: {names:?}");
            for name in &names {
                let d = doc(name).unwrap_or_else(|| panic!("`{name}` is registered but not in the catalog"));
                assert_eq!(d.kind, kind, "{name}");
                let mut accepted = accepted_keys(kind, name);
                let mut documented: Vec<String> = d.params.iter().map(|p| p.name.to_string()).collect();
                accepted.sort();
                documented.sort();
                assert_eq!(accepted, documented, "`{name}`: the keys its table accepts vs the documented ones");
            }
            for d in TYPES.iter().filter(|d| d.kind == kind) {
                assert!(names.iter().any(|n| n == d.name), "`{}` is in the catalog but not registered", d.name);
            }
        }
    }

    /// `nrfl new TYPE` gives a scenario that builds, uses the type, and whose
    /// listed defaults are the type's own (second route: the Rust defaults).
    #[test]
    fn every_new_scenario_builds_and_defaults_are_the_types_own() {
        for d in TYPES {
            let text = new_scenario(d.name).unwrap();
            let s = crate::scenario::from_str(&text, d.name, &[]).unwrap_or_else(|e| panic!("`nrfl new {}`: {e:#}", d.name));
            let t = s.resolved[d.kind.table()]["type"].as_str().unwrap().to_string();
            assert_eq!(t, d.name);
        }
        let fj2 = nrfl_models::FlexJoint2::default();
        let (_, fj2_keys) = keys("flexjoint2").unwrap();
        let default = |k: &str| match &fj2_keys.iter().find(|i| i.name == k).unwrap().default {
            Default::Value(v) => v.as_float().unwrap(),
            other => panic!("{k}: {other:?}"),
        };
        assert_eq!((default("p7"), default("k2"), default("p4")), (fj2.p7, fj2.k2, fj2.p4));
        let (_, fj_keys) = keys("flexjoint").unwrap();
        assert!(fj_keys.iter().filter(|k| k.default == Default::Required).count() == 4, "links, m2, m3, stiffness are required");
    }

    #[test]
    fn an_unknown_type_names_the_registered_ones() {
        let e = describe("flexjoint5").unwrap_err().to_string();
        assert!(e.contains("`flexjoint5`") && e.contains("flexjoint2") && e.contains("chained-switching"), "{e}");
        assert!(!e.contains(" type,"), "the location word of serde's message is not a type: {e}");
    }
}
