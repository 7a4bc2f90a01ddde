//! Scenario files: TOML in, validated plant / controller / initial state /
//! simulation settings out. `--set KEY=VALUE` overrides any key by its dotted
//! path before anything is deserialized.

use std::path::Path;

use anyhow::{Context, Result, anyhow, bail};
use std::sync::Arc;

use nrfl_core::{Controller, ControllerSpec, Plant};
use nrfl_sim::run::{SimConfig, SimProblem, check_problem};
use serde::Deserialize;

/// The `[initial]` table of a scenario: `q` and `qdot` (default zero) for
/// mechanical plants (those that offer `Plant::as_lagrangian`), `x` otherwise.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub qdot: Option<Vec<f64>>,
}

/// The plant's state from `[initial]`: $[q, \dot q]$ for a mechanical plant, `x` otherwise.
pub fn initial_state(plant: &dyn Plant, init: &InitialSpec) -> Result<Vec<f64>> {
    let vector = |key: &str, v: &[f64], n: usize| nrfl_core::error::require_vector(key, v, n).map_err(|e| anyhow!("{e}"));
    match plant.as_lagrangian() {
        Some(l) => {
            let nq = l.n_q();
            if init.x.is_some() {
                bail!(
                    "`initial.x` is not used by this mechanical plant: give `initial.q` ({nq} positions) and `initial.qdot` (default zero)"
                );
            }
            let q = init
                .q
                .as_ref()
                .ok_or_else(|| anyhow!("`initial.q` is missing: give the {nq} positions ({})", plant.state_names()[..nq].join(", ")))?;
            vector("initial.q", q, nq)?;
            let zero = vec![0.0; nq];
            let qd = init.qdot.as_ref().unwrap_or(&zero);
            vector("initial.qdot", qd, nq)?;
            Ok(q.iter().chain(qd).copied().collect())
        }
        None => {
            if init.q.is_some() || init.qdot.is_some() {
                bail!("`initial.q`/`initial.qdot` are for mechanical plants: give `initial.x` ({} states)", plant.n_states());
            }
            let x = init.x.as_ref().ok_or_else(|| {
                anyhow!("`initial.x` is missing: give the {} states of the plant ({})", plant.n_states(), plant.state_names().join(", "))
            })?;
            vector("initial.x", x, plant.n_states())?;
            Ok(x.clone())
        }
    }
}

/// A scenario as written (unchecked).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub description: Option<String>,
    pub plant: Box<dyn Plant>,
    pub controller: Box<dyn ControllerSpec>,
    #[serde(default)]
    pub initial: InitialSpec,
    #[serde(default)]
    pub sim: SimConfig,
}

/// A scenario checked once: ready to run.
#[derive(Debug)]
pub struct Scenario {
    pub name: String,
    pub plant: Arc<dyn Plant>,
    pub controller: Arc<dyn Controller>,
    pub x0: Vec<f64>,
    pub sim: SimConfig,
    /// The resolved TOML (after overrides), for the record.
    pub resolved: toml::Table,
}

impl Scenario {
    pub fn problem(&self) -> SimProblem<'_> {
        SimProblem { plant: self.plant.as_ref(), controller: self.controller.as_ref(), x0: &self.x0, t0: 0.0 }
    }
}

/// Parses a `--set` value as TOML (`2`, `[5, 0, 0.78]`, `"dop853"`), falling
/// back to a bare string (`method=dop853`).
fn parse_value(raw: &str) -> toml::Value {
    match format!("v = {raw}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").unwrap_or_else(|| toml::Value::String(raw.into())),
        Err(_) => toml::Value::String(raw.into()),
    }
}

/// Applies `KEY=VALUE` with a dotted key, creating tables as needed.
pub fn apply_override(table: &mut toml::Table, assignment: &str) -> Result<()> {
    let (key, raw) =
        assignment.split_once('=').ok_or_else(|| anyhow!("--set `{assignment}`: expected KEY=VALUE, e.g. --set controller.lambda=2"))?;
    let key = key.trim();
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        bail!("--set `{assignment}`: `{key}` is not a dotted key like plant.d3");
    }
    // scenario tables nest a few levels (controller.model.d3): a deeper key is a typo
    const MAX_DEPTH: usize = 8;
    if parts.len() > MAX_DEPTH {
        bail!(
            "--set `{}...`: the key has {} levels; scenario keys have at most {MAX_DEPTH}",
            key.chars().take(40).collect::<String>(),
            parts.len()
        );
    }
    let raw_value = raw.trim();
    if let Ok(v) = raw_value.parse::<f64>()
        && !v.is_finite()
        && !raw_value.to_ascii_lowercase().contains("inf")
        && !raw_value.to_ascii_lowercase().contains("nan")
    {
        bail!("--set `{key}={raw_value}`: the number is out of the f64 range (|x| < 1.8e308)");
    }
    let mut cur = table;
    for (i, part) in parts[..parts.len() - 1].iter().enumerate() {
        let entry = cur.entry(part.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = entry.as_table_mut().ok_or_else(|| anyhow!("--set `{assignment}`: `{}` is not a table", parts[..=i].join(".")))?;
    }
    cur.insert(parts[parts.len() - 1].to_string(), parse_value(raw.trim()));
    Ok(())
}

/// Reads a scenario file and applies the overrides.
pub fn load_table(path: &Path, overrides: &[String]) -> Result<toml::Table> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read scenario `{}`", path.display()))?;
    let mut table: toml::Table =
        text.parse().map_err(|e: toml::de::Error| anyhow!("`{}` is not valid TOML: {}", path.display(), one_line(&e.to_string())))?;
    for o in overrides {
        apply_override(&mut table, o)?;
    }
    Ok(table)
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Deserializes the typed table `key` (`plant`, `controller`) with an error
/// that names the field.
///
/// The tables are internally tagged (`type = ...`); typetag buffers such a
/// table before it knows the type, and a type error inside the buffer comes
/// out naming only the table (`expected f64 in plant`). On that error path
/// the field is found by removal: serde reports a wrong-typed or unknown
/// entry while it visits the entries, before it checks for missing fields, so
/// the culprit is the one entry whose removal changes the error.
pub(crate) fn deserialize_named<T: serde::de::DeserializeOwned>(key: &str, value: &toml::Value) -> Result<T> {
    let attempt = |v: toml::Value| v.try_into::<T>().map_err(|e: toml::de::Error| one_line(&e.to_string()));
    let message = match attempt(value.clone()) {
        Ok(v) => return Ok(v),
        Err(m) => m,
    };
    // toml appends ` in `plant``; the located key replaces it
    let bare = message.strip_suffix(&format!(" in `{key}`")).unwrap_or(&message).to_string();
    if let Some(unknown_type) = bare.strip_suffix(" in `type`") {
        return Err(anyhow!("`{key}.type`: {}", unknown_type.replacen("unknown variant", "unknown type", 1)));
    }
    if let toml::Value::Table(t) = value {
        for field in t.keys().filter(|k| k.as_str() != "type") {
            let mut without = t.clone();
            without.remove(field);
            if attempt(toml::Value::Table(without)).err().as_deref() != Some(message.as_str()) {
                return Err(anyhow!("`{key}.{field}`: {bare}"));
            }
        }
    }
    Err(anyhow!("`{key}`: {bare}"))
}

/// Deserializes and checks a resolved scenario: plant parameters, controller
/// (against the plant), initial state.
pub fn build_unchecked(mut table: toml::Table, fallback_name: &str) -> Result<Scenario> {
    // [sweep] belongs to `nrfl sweep`; a sweep scenario is also a valid simulate scenario.
    let sweep = table.remove("sweep");
    for key in ["plant", "controller"] {
        match table.get(key) {
            None => bail!("the scenario has no [{key}] table: add one with a `type` key"),
            Some(v) if !v.is_table() => bail!("`{key}` must be a table ([{key}] with a `type` key), got `{v}`"),
            Some(v) if v.get("type").is_none() => {
                bail!("[{key}] has no `type`: add e.g. type = \"{}\"", if key == "plant" { "ppr" } else { "chained-linearizing" })
            }
            _ => {}
        }
    }
    // the plant first: an error names its field, not the model's
    deserialize_named::<Box<dyn Plant>>("plant", &table["plant"])?.validate().map_err(|e| anyhow!("{e}"))?;
    // [controller.model]: plant parameters the controller's internal model uses
    // instead of the simulated plant's (robustness to model mismatch).
    let mut ctable = table.clone();
    let model_overrides = ctable.get_mut("controller").and_then(|c| c.as_table_mut()).and_then(|c| c.remove("model"));
    let model_plant: Option<Box<dyn Plant>> = match model_overrides {
        None => None,
        Some(toml::Value::Table(over)) => {
            let mut pt = table.get("plant").and_then(|p| p.as_table()).cloned().unwrap_or_default();
            for (k, v) in over {
                if k == "type" {
                    bail!("`controller.model.type`: the model is the plant's type with other parameters; give only parameters");
                }
                pt.insert(k, v);
            }
            let p: Box<dyn Plant> = deserialize_named("controller.model", &toml::Value::Table(pt))?;
            // the model's parameters are named as the user wrote them
            p.validate().map_err(|e| anyhow!("{}", e.to_string().replace("`plant.", "`controller.model.")))?;
            Some(p)
        }
        Some(other) => bail!("`controller.model` must be a table of plant parameters, got `{other}`"),
    };
    // the typed tables first, so that an error names the field
    deserialize_named::<Box<dyn ControllerSpec>>("controller", &ctable["controller"])?;
    let file: ScenarioFile =
        toml::Value::Table(ctable.clone()).try_into().map_err(|e: toml::de::Error| anyhow!("scenario: {}", one_line(&e.to_string())))?;
    if let Some(s) = sweep {
        table.insert("sweep".into(), s);
    }
    file.plant.validate().map_err(|e| anyhow!("{e}"))?;
    let model = model_plant.as_deref().unwrap_or(file.plant.as_ref());
    let controller = file.controller.build(model).map_err(|e| anyhow!("{e}"))?;
    let x0 = initial_state(file.plant.as_ref(), &file.initial)?;
    let scenario = Scenario {
        name: file.name.unwrap_or_else(|| fallback_name.to_string()),
        plant: Arc::from(file.plant),
        controller: Arc::from(controller),
        x0,
        sim: file.sim,
        resolved: table,
    };
    Ok(scenario)
}

/// [`build_unchecked`] plus the run's own checks (dimensions, finite start, not on a singular surface).
pub fn build(table: toml::Table, fallback_name: &str) -> Result<Scenario> {
    let scenario = build_unchecked(table, fallback_name)?;
    check_problem(&scenario.problem(), &scenario.sim).map_err(|e| anyhow!("{e}"))?;
    Ok(scenario)
}

/// Loads, overrides and builds a scenario file.
pub fn load(path: &Path, overrides: &[String]) -> Result<Scenario> {
    let table = load_table(path, overrides)?;
    let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    build(table, &name)
}

/// Builds a scenario from TOML text (the scenarios shipped inside the binary).
pub fn from_str(text: &str, name: &str, overrides: &[String]) -> Result<Scenario> {
    let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| anyhow!("{name}: {e}"))?;
    for o in overrides {
        apply_override(&mut table, o)?;
    }
    build(table, name)
}
