//! Scenario files: TOML in, validated plant / controller / initial state /
//! simulation settings out. `--set KEY=VALUE` overrides any key by its dotted
//! path before anything is deserialized.

use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};
use nrfl_core::{Controller, ControllerSpec, InitialSpec, Plant};
use nrfl_sim::run::{check_problem, SimConfig, SimProblem};
use serde::Deserialize;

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
    pub plant: Box<dyn Plant>,
    pub controller: Box<dyn Controller>,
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
    let (key, raw) = assignment
        .split_once('=')
        .ok_or_else(|| anyhow!("--set `{assignment}`: expected KEY=VALUE, e.g. --set controller.lambda=2"))?;
    let key = key.trim();
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        bail!("--set `{assignment}`: `{key}` is not a dotted key like plant.d3");
    }
    let mut cur = table;
    for (i, part) in parts[..parts.len() - 1].iter().enumerate() {
        let entry = cur.entry(part.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = entry
            .as_table_mut()
            .ok_or_else(|| anyhow!("--set `{assignment}`: `{}` is not a table", parts[..=i].join(".")))?;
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
    // [controller.model]: plant parameters the controller's internal model uses
    // instead of the simulated plant's (robustness to model mismatch).
    let mut ctable = table.clone();
    let model_overrides = ctable
        .get_mut("controller")
        .and_then(|c| c.as_table_mut())
        .and_then(|c| c.remove("model"));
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
            let p: Box<dyn Plant> = toml::Value::Table(pt)
                .try_into()
                .map_err(|e: toml::de::Error| anyhow!("controller.model: {}", one_line(&e.to_string())))?;
            p.validate().map_err(|e| anyhow!("controller.model: {e}"))?;
            Some(p)
        }
        Some(other) => bail!("`controller.model` must be a table of plant parameters, got `{other}`"),
    };
    let file: ScenarioFile = toml::Value::Table(ctable.clone())
        .try_into()
        .map_err(|e: toml::de::Error| anyhow!("scenario: {}", one_line(&e.to_string())))?;
    if let Some(s) = sweep {
        table.insert("sweep".into(), s);
    }
    file.plant.validate().map_err(|e| anyhow!("{e}"))?;
    let model = model_plant.as_deref().unwrap_or(file.plant.as_ref());
    let controller = file.controller.build(model).map_err(|e| anyhow!("{e}"))?;
    let x0 = file.plant.initial_state(&file.initial).map_err(|e| anyhow!("{e}"))?;
    let scenario = Scenario {
        name: file.name.unwrap_or_else(|| fallback_name.to_string()),
        plant: file.plant,
        controller,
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
