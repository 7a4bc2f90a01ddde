//! `nrfl figures`: the papers' figures regenerated from the shipped scenarios.

use std::path::Path;

use anyhow::{Context, Result, bail};

use crate::output::{SummaryFile, Trajectory, run, summary_file, write_csv, write_json};
use crate::plot::{Panel, draw};
use crate::scenario;

/// The scenarios shipped with nrfl, by name (embedded so `figures` runs anywhere).
pub const SCENARIOS: &[(&str, &str)] = &[
    ("ppr-in-d", include_str!("../../../scenarios/ppr-in-d.toml")),
    ("ppr-in-w", include_str!("../../../scenarios/ppr-in-w.toml")),
    ("ppr-switching", include_str!("../../../scenarios/ppr-switching.toml")),
    ("chained-in-d", include_str!("../../../scenarios/chained-in-d.toml")),
    ("chained-switching", include_str!("../../../scenarios/chained-switching.toml")),
    ("flexjoint2-backstepping", include_str!("../../../scenarios/flexjoint2-backstepping.toml")),
    ("flexjoint3-linearizing", include_str!("../../../scenarios/flexjoint3-linearizing.toml")),
];

fn scenario_text(name: &str) -> &'static str {
    SCENARIOS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t).unwrap_or("")
}

fn status(s: &SummaryFile) -> String {
    let cert = match &s.certificate {
        Some(c) => {
            let sets: Vec<String> = c
                .iter()
                .filter_map(|(k, v)| {
                    k.strip_prefix("in_")
                        .map(|n| format!("{} {}", if v.as_bool() == Some(true) { "in" } else { "not in" }, n.to_uppercase()))
                })
                .collect();
            let t = c.get("singular_time").and_then(|v| v.as_f64());
            format!("x0 {}{}", sets.join(", "), t.map(|t| format!(" (linear z3(t) = 0 at t = {t:.3} s)")).unwrap_or_default())
        }
        None => String::new(),
    };
    let outcome = match &s.singular_surface {
        Some(surf) => format!("run stopped at the singular surface {surf} at t = {:.3} s", s.t_final),
        None => format!("outcome: {} at t = {:.2} s, |x| = {:.1e}", s.outcome, s.t_final, s.final_norm),
    };
    format!("{cert}; {outcome}; {} switches; max |F| = {:.1} N", s.switches, s.max_abs_input)
}

fn markers(s: &SummaryFile) -> Vec<f64> {
    s.switch_log.iter().map(|w| w.t).collect()
}

fn panel(t: &Trajectory, s: &SummaryFile, title: &str, y: &str, cols: &[(&str, &str)]) -> Panel {
    Panel {
        title: title.into(),
        x_label: "t (s)".into(),
        y_label: y.into(),
        series: cols.iter().map(|(c, label)| (label.to_string(), t.series(c))).collect(),
        markers: markers(s),
    }
}

/// Figures 1-3 (or 4-6) of the chained-form paper for one PPR scenario.
fn ppr_figures(out: &Path, name: &str, first: usize, suffix: &str, heading: &str, note: &str) -> Result<SummaryFile> {
    let sc = scenario::from_str(scenario_text(name), name, &[])?;
    let (r, traj) = run(&sc)?;
    let summary = summary_file(&sc, &r);
    write_csv(&out.join(format!("{name}.csv")), &traj)?;
    write_json(&out.join(format!("{name}.summary.json")), &summary)?;
    let q0 = &sc.x0;
    let start = format!(
        "q0 = ({:.3}, {:.3}, {:.4} pi), qdot0 = ({:.2}, {:.2}, {:.2})",
        q0[0],
        q0[1],
        q0[2] / std::f64::consts::PI,
        q0[3],
        q0[4],
        q0[5]
    );
    let figs = [
        ("coordinates", "generalized coordinates", "q (m, m, rad)", vec![("q1", "q1 (m)"), ("q2", "q2 (m)"), ("q3", "q3 (rad)")]),
        ("velocities", "generalized velocities", "dq (m/s, m/s, rad/s)", vec![("dq1", "dq1"), ("dq2", "dq2"), ("dq3", "dq3")]),
        ("forces", "applied forces", "F (N)", vec![("Fx", "Fx"), ("Fy", "Fy")]),
    ];
    for (k, (file, what, y, cols)) in figs.iter().enumerate() {
        let n = first + k;
        let caption = format!("The chained-form paper, Fig. {n}{suffix}: {heading}, {what}\n{start}\n{}{note}", status(&summary));
        let p = panel(&traj, &summary, what, y, cols);
        draw(&out.join(format!("fig{n}{suffix}_{file}.png")), &caption, &[p])?;
    }
    Ok(summary)
}

/// Figures 1-3 of the backstepping paper: the 2-link flexible-joint robot (22) under (32)
/// (corrected) and backstepping on the chain (31), from $q(0) = [0, \pi/4, 0, \pi/8]$.
fn flexjoint_figures(out: &Path, name: &str) -> Result<SummaryFile> {
    let sc = scenario::from_str(scenario_text(name), name, &[])?;
    let (r, traj) = run(&sc)?;
    let summary = summary_file(&sc, &r);
    write_csv(&out.join(format!("{name}.csv")), &traj)?;
    write_json(&out.join(format!("{name}.summary.json")), &summary)?;
    let x0 = &sc.x0;
    let pi = std::f64::consts::PI;
    let start = format!(
        "q(0) = ({:.3}, {:.4} pi, {:.3}, {:.4} pi), qdot(0) = 0; Table 1; backstepping gains ours (the paper prints none)",
        x0[0],
        x0[1] / pi,
        x0[2],
        x0[3] / pi
    );
    let fin = &summary.final_state;
    let end = format!(
        "outcome: {} at t = {:.2} s, q(T) = ({:.2e}, {:.2e}, {:.2e}, {:.6}) (q_e = (0, 0, 0, p7/k2)); max |tau| = {:.1} N m",
        summary.outcome, summary.t_final, fin[0], fin[1], fin[2], fin[3], summary.max_abs_input
    );
    let figs = [
        ("link_positions", "link positions", "q1 (rad)", vec![("q1_1", "q1,1"), ("q1_2", "q1,2")]),
        (
            "velocities",
            "link and motor velocities",
            "dq (rad/s)",
            vec![("dq1_1", "dq1,1"), ("dq1_2", "dq1,2"), ("dq2_1", "dq2,1"), ("dq2_2", "dq2,2")],
        ),
        ("torques", "joint torques", "tau (N m)", vec![("tau_1", "tau1"), ("tau_2", "tau2")]),
    ];
    for (k, (file, what, y, cols)) in figs.iter().enumerate() {
        let n = 1 + k;
        let caption =
            format!("The backstepping paper, Fig. {n}: flexible-joint robot (22) under (32) and backstepping, {what}\n{start}\n{end}");
        let p = panel(&traj, &summary, what, y, cols);
        draw(&out.join(format!("fig{n}_{file}.png")), &caption, &[p])?;
    }
    Ok(summary)
}

/// The linearization paper's (it prints no simulation): the global nonregular linearizing
/// controller (27) on the 3-link flexible-joint robot of `flexjoint3-linearizing.toml`.
fn seed000_figure(out: &Path) -> Result<SummaryFile> {
    let name = "flexjoint3-linearizing";
    let sc = scenario::from_str(scenario_text(name), name, &[])?;
    let (r, traj) = run(&sc)?;
    let summary = summary_file(&sc, &r);
    write_csv(&out.join(format!("{name}.csv")), &traj)?;
    write_json(&out.join(format!("{name}.summary.json")), &summary)?;
    let caption = format!(
        "The linearization paper: 3-link flexible-joint robot under the global linearizing controller (27)\nlinearizing output q1,1 (relative degree 12), v = -Lz, scenario {name}.toml\noutcome: {} at t = {:.2} s, |x - x_e| = {:.1e}; max |tau| = {:.2} N m",
        summary.outcome, summary.t_final, summary.final_norm, summary.max_abs_input
    );
    let panels = [
        panel(&traj, &summary, "link positions", "q1 (rad)", &[("q1_1", "q1,1"), ("q1_2", "q1,2"), ("q1_3", "q1,3")]),
        panel(&traj, &summary, "motor positions", "q2 (rad)", &[("q2_1", "q2,1"), ("q2_2", "q2,2"), ("q2_3", "q2,3")]),
        panel(&traj, &summary, "joint torques", "tau (N m)", &[("tau_1", "tau1"), ("tau_2", "tau2"), ("tau_3", "tau3")]),
    ];
    draw(&out.join("fig_seed000_linearizing.png"), &caption, &panels)?;
    Ok(summary)
}

/// Regenerates the figures of `paper` into `out`.
/// Regenerates a paper's figures into `out`: drawn into a temporary folder
/// first, then moved in, so an existing file of the same name is replaced only
/// with `force` (and a failed run leaves `out` as it was).
pub fn figures(paper: &str, out: &Path, force: bool) -> Result<Vec<SummaryFile>> {
    let paper = match paper {
        "000" | "linearization" => "000",
        "001" | "chained" => "001",
        "002" | "backstepping" => "002",
        _ => bail!("--paper `{paper}`: choose linearization (000), chained (001) or backstepping (002)"),
    };
    if out.exists() && !out.is_dir() {
        bail!("--out `{}` is a file: give a folder", out.display());
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create `{}`", out.display()))?;
    let tmp = out.join(format!(".nrfl-figures-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).with_context(|| format!("cannot create `{}`", tmp.display()))?;
    let result = (|| -> Result<Vec<SummaryFile>> {
        let summaries = figures_into(paper, &tmp)?;
        let mut names: Vec<std::ffi::OsString> = std::fs::read_dir(&tmp)?.map(|e| e.map(|e| e.file_name())).collect::<Result<_, _>>()?;
        names.sort();
        if !force && let Some(n) = names.iter().find(|n| out.join(n).exists()) {
            bail!("`{}` exists: pass --force to overwrite the figures in `{}`", out.join(n).display(), out.display());
        }
        for n in &names {
            std::fs::rename(tmp.join(n), out.join(n)).with_context(|| format!("cannot write `{}`", out.join(n).display()))?;
        }
        Ok(summaries)
    })();
    let _ = std::fs::remove_dir_all(&tmp);
    result
}

fn figures_into(paper: &str, out: &Path) -> Result<Vec<SummaryFile>> {
    match paper {
        "001" => Ok(vec![
            ppr_figures(out, "ppr-in-d", 1, "", "PPR robot under (25), printed start", "")?,
            ppr_figures(
                out,
                "ppr-in-w",
                1,
                "b",
                "PPR robot under (25), nearest start in W",
                "\nchanged: printed x0 with x2 = -2.2 (not -2.5), mapped back by (32); the printed start reaches x5 = 0",
            )?,
            ppr_figures(out, "ppr-switching", 4, "", "PPR robot under the switching controller (27), repaired", "")?,
        ]),
        "002" => Ok(vec![flexjoint_figures(out, "flexjoint2-backstepping")?]),
        "000" => Ok(vec![seed000_figure(out)?]),
        other => bail!("--paper {other}: unknown paper; choose 000, 001 or 002"),
    }
}
