//! `nrfl animate`: an animated GIF of the mechanism moving along a trajectory.
//!
//! Two families are drawn: the PPR robot of Ge, Sun, Lee and Spong, section 5
//! ((30): two prismatic joints $q_1$ (along $y$, it carries everything) and
//! $q_2$ (along $x$), a passive revolute joint $q_3$, the end effector at
//! $(q_2 + l_3\cos q_3,\ q_1 + l_3\sin q_3)$ pushed by $F = (F_x, F_y)$), and
//! the $n$-link flexible-joint arms (links at relative angles $q_{1,i}$,
//! rotor $i$ at joint $i$ turning relative to link $i-1$ by $q_{2,i}$, the
//! spring twisted by $q_{1,i} - q_{2,i}$). Chained-form plants are not
//! mechanisms and are refused.
//!
//! Frames are resampled from the trajectory at fixed animation times (linear
//! interpolation between output rows), so the GIF plays at `speed` simulated
//! seconds per real second whatever the solver's output step was.

use std::path::Path;

use anyhow::{Context, Result, anyhow, bail};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontStyle;

use nrfl_core::Plant;

use crate::output::Trajectory;

/// How to draw one plant: its geometry and what the frame must say about it.
#[derive(Debug, Clone, PartialEq)]
pub enum Mechanism {
    /// The PPR robot (30) with link length `l3`.
    Ppr { l3: f64, note: String },
    /// A planar chain of `lengths.len()` links with flexible joints.
    Arm { lengths: Vec<f64>, note: String },
}

impl Mechanism {
    /// The position columns the drawing reads.
    fn columns(&self) -> Vec<String> {
        match self {
            Mechanism::Ppr { .. } => ["q1", "q2", "q3"].map(String::from).to_vec(),
            Mechanism::Arm { lengths, .. } => {
                let n = lengths.len();
                (1..=n).map(|i| format!("q1_{i}")).chain((1..=n).map(|i| format!("q2_{i}"))).collect()
            }
        }
    }
}

/// The drawing of a plant from its parameters (as the scenario gives them).
pub fn mechanism(plant: &dyn Plant) -> Result<Mechanism> {
    // the plant's own serialization carries its typetag name and parameters
    let mut v = serde_json::to_value(plant).map_err(|e| anyhow!("cannot read the plant's parameters: {e}"))?;
    let kind = v.get("type").and_then(|t| t.as_str()).unwrap_or("").to_string();
    if let Some(m) = v.as_object_mut() {
        m.remove("type");
    }
    match kind.as_str() {
        "ppr" => {
            let p: nrfl_models::PprRobot = serde_json::from_value(v).map_err(|e| anyhow!("plant ppr: {e}"))?;
            Ok(Mechanism::Ppr { l3: p.l3, note: format!("PPR robot (30), l3 = {} m", p.l3) })
        }
        "flexjoint" => {
            let p: nrfl_models::FlexJoint = serde_json::from_value(v).map_err(|e| anyhow!("plant flexjoint: {e}"))?;
            let n = p.n_links();
            Ok(match &p.links {
                nrfl_models::flexjoint::LinkInertia::PlanarArm { lengths, .. } if lengths.len() == n => {
                    Mechanism::Arm { lengths: lengths.clone(), note: format!("{n}-link flexible-joint arm (19), planar") }
                }
                _ => Mechanism::Arm { lengths: vec![1.0; n], note: format!("{n}-link arm (19), constant M1: unit lengths (schematic)") },
            })
        }
        "flexjoint2" => Ok(Mechanism::Arm {
            lengths: vec![1.0; 2],
            note: "2-link robot (22), no lengths in the model: unit lengths (schematic)".into(),
        }),
        "chained" => bail!(
            "plant `chained` is the chained form (16), not a mechanism: no mechanism drawing exists (animate draws ppr, flexjoint, flexjoint2)"
        ),
        other => bail!("plant `{other}` has no mechanism drawing (animate draws ppr, flexjoint, flexjoint2)"),
    }
}

/// The drawing guessed from the CSV's columns alone (no scenario): the PPR
/// robot with the parameters of Table 1, or an arm of unit links.
pub fn mechanism_from_header(header: &[String]) -> Result<Mechanism> {
    let has = |c: &str| header.iter().any(|h| h == c);
    if ["q1", "q2", "q3", "Fx", "Fy"].iter().all(|c| has(c)) {
        let l3 = nrfl_models::PprRobot::default().l3;
        return Ok(Mechanism::Ppr { l3, note: format!("PPR robot (30), Table 1 (no --scenario), l3 = {l3} m") });
    }
    let n = (1..).take_while(|i| has(&format!("q1_{i}")) && has(&format!("q2_{i}"))).count();
    if n >= 1 {
        return Ok(Mechanism::Arm { lengths: vec![1.0; n], note: format!("{n}-link arm, no --scenario: unit lengths (schematic)") });
    }
    if has("x1") && !has("q1") {
        bail!(
            "the CSV's columns are a chained-form state (x1, x2, ...): no mechanism drawing exists (animate draws ppr, flexjoint, flexjoint2)"
        );
    }
    bail!(
        "the CSV's columns ({}) match no drawable plant: pass --scenario FILE",
        header.iter().take(6).cloned().collect::<Vec<_>>().join(", ")
    )
}

/// Reads a trajectory CSV as `simulate --out` writes it: a `t` column first,
/// numbers (empty = undefined), an optional `mode` column of names.
pub fn read_trajectory(path: &Path) -> Result<Trajectory> {
    let mut r = csv::ReaderBuilder::new().from_path(path).with_context(|| format!("cannot read trajectory `{}`", path.display()))?;
    let header: Vec<String> =
        r.headers().with_context(|| format!("`{}`: no CSV header", path.display()))?.iter().map(String::from).collect();
    if header.first().map(String::as_str) != Some("t") {
        bail!("`{}` is not a trajectory CSV: the first column must be `t` (as `nrfl simulate --out` writes)", path.display());
    }
    let mode_col = header.iter().position(|h| h == "mode");
    let mut rows = Vec::new();
    let mut modes = Vec::new();
    for (i, rec) in r.records().enumerate() {
        let line = i + 2;
        let rec = rec.map_err(|e| anyhow!("`{}` line {line}: {e}", path.display()))?;
        if rec.len() != header.len() {
            bail!("`{}` line {line}: {} fields, the header has {}", path.display(), rec.len(), header.len());
        }
        let mut row = Vec::with_capacity(header.len());
        for (j, f) in rec.iter().enumerate() {
            if Some(j) == mode_col {
                modes.push(f.to_string());
                row.push(f64::NAN);
                continue;
            }
            let f = f.trim();
            row.push(if f.is_empty() {
                f64::NAN
            } else {
                f.parse::<f64>().map_err(|_| anyhow!("`{}` line {line}, column `{}`: `{f}` is not a number", path.display(), header[j]))?
            });
        }
        let t = row[0];
        if !t.is_finite() {
            bail!("`{}` line {line}: t is not a finite number", path.display());
        }
        if let Some(prev) = rows.last().map(|r: &Vec<f64>| r[0])
            && t < prev
        {
            bail!("`{}` line {line}: t = {t} goes back in time (previous row t = {prev})", path.display());
        }
        rows.push(row);
    }
    if rows.is_empty() {
        bail!("`{}` has a header but no rows", path.display());
    }
    Ok(Trajectory { header, rows, n_states: 0, n_inputs: 0, n_transformed: 0, modes: mode_col.map(|_| modes) })
}

/// Frame timing and size.
#[derive(Debug, Clone)]
pub struct Options {
    /// Frames per second asked for (the GIF stores delays in 1/100 s: the rate played is 100 / round(100 / fps)).
    pub fps: f64,
    /// Simulated seconds per second of animation.
    pub speed: f64,
    /// At most this many frames: a longer animation is sped up to fit.
    pub max_frames: usize,
    pub width: u32,
    pub height: u32,
    /// Simulated time window (default: the whole trajectory).
    pub from: Option<f64>,
    pub to: Option<f64>,
    pub title: String,
}

impl Default for Options {
    fn default() -> Self {
        Options { fps: 15.0, speed: 1.0, max_frames: 300, width: 480, height: 360, from: None, to: None, title: String::new() }
    }
}

/// Parses `WxH`, e.g. `480x360`.
pub fn parse_size(s: &str) -> Result<(u32, u32)> {
    let bad = || anyhow!("--size `{s}`: expected WIDTHxHEIGHT in pixels, e.g. 480x360 (each 160..=2000)");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h): (u32, u32) = (w.trim().parse().map_err(|_| bad())?, h.trim().parse().map_err(|_| bad())?);
    if !(160..=2000).contains(&w) || !(160..=2000).contains(&h) {
        return Err(bad());
    }
    Ok((w, h))
}

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    pub frames: usize,
    /// The rate the GIF plays at (frames per second).
    pub fps: f64,
    /// The speed used (raised above the one asked for when `max_frames` binds).
    pub speed: f64,
    pub bytes: u64,
}

/// The frame plan: delay in 1/100 s, animation times, speed actually used.
pub fn plan(t0: f64, t1: f64, o: &Options) -> Result<(u32, Vec<f64>, f64)> {
    // browsers play GIF delays below 2/100 s as 1/10 s: 50 fps is the honest maximum
    if !(o.fps.is_finite() && o.fps > 0.0 && o.fps <= 50.0) {
        bail!("--fps {}: give a rate in (0, 50] frames per second (GIF delays are whole 1/100 s)", o.fps);
    }
    if !(o.speed.is_finite() && o.speed > 0.0) {
        bail!("--speed {}: give a positive number of simulated seconds per second", o.speed);
    }
    if o.max_frames < 2 {
        bail!("--max-frames {}: give at least 2", o.max_frames);
    }
    let delay = ((100.0 / o.fps).round() as u32).max(2);
    let real_dt = f64::from(delay) / 100.0;
    let span = t1 - t0;
    let mut speed = o.speed;
    if span / (speed * real_dt) + 1.0 > o.max_frames as f64 {
        speed = span / (real_dt * (o.max_frames - 1) as f64);
    }
    let h = speed * real_dt;
    // the small slack keeps the last output row when span is a whole number of frames
    let n = ((span / h) * (1.0 + 1e-12)).floor() as usize + 1;
    let times = (0..n.min(o.max_frames)).map(|k| t0 + k as f64 * h).collect();
    Ok((delay, times, speed))
}

/// Linear interpolation of column `j` at time `t` (rows sorted by `t`);
/// an undefined neighbour gives the other one.
fn sample(rows: &[Vec<f64>], j: usize, t: f64) -> f64 {
    let k = rows.partition_point(|r| r[0] <= t);
    if k == 0 {
        return rows[0][j];
    }
    if k == rows.len() {
        return rows[k - 1][j];
    }
    let (a, b) = (&rows[k - 1], &rows[k]);
    let w = if b[0] > a[0] { (t - a[0]) / (b[0] - a[0]) } else { 0.0 };
    match (a[j].is_finite(), b[j].is_finite()) {
        (true, true) => a[j] + w * (b[j] - a[j]),
        (true, false) => a[j],
        _ => b[j],
    }
}

/// The last row at or before `t`.
fn row_at(rows: &[Vec<f64>], t: f64) -> usize {
    rows.partition_point(|r| r[0] <= t).saturating_sub(1)
}

/// PPR geometry: the revolute joint $(q_2, q_1)$ and the end effector
/// $(q_2 + l_3\cos q_3,\ q_1 + l_3\sin q_3)$, whose Jacobian is the $J$ of (30).
pub fn ppr_points(l3: f64, q: [f64; 3]) -> ((f64, f64), (f64, f64)) {
    let joint = (q[1], q[0]);
    (joint, (q[1] + l3 * q[2].cos(), q[0] + l3 * q[2].sin()))
}

/// Arm geometry: the joint points $P_0 = 0, \dots, P_n$ (the tip) for link
/// angles `q1` relative to the previous link, $\theta_k = \sum_{j \le k} q_{1,j}$.
pub fn arm_points(lengths: &[f64], q1: &[f64]) -> Vec<(f64, f64)> {
    let mut p = vec![(0.0, 0.0)];
    let (mut th, mut x, mut y) = (0.0, 0.0, 0.0);
    for (l, q) in lengths.iter().zip(q1) {
        th += q;
        x += l * th.cos();
        y += l * th.sin();
        p.push((x, y));
    }
    p
}

/// Column indices, or a one-line error naming the missing column.
fn indices(t: &Trajectory, names: &[String], what: &str) -> Result<Vec<usize>> {
    names
        .iter()
        .map(|n| {
            t.header
                .iter()
                .position(|h| h == n)
                .ok_or_else(|| anyhow!("the trajectory has no column `{n}` of the {what}: is it this plant's trajectory?"))
        })
        .collect()
}

const INK: RGBColor = RGBColor(40, 40, 40);
const STEEL: RGBColor = RGBColor(140, 140, 150);
const LINK: RGBColor = RGBColor(31, 119, 180);
const TRACE: RGBColor = RGBColor(170, 170, 170);
const FX: RGBColor = RGBColor(214, 39, 40);
const FY: RGBColor = RGBColor(44, 160, 44);
const MOTOR: RGBColor = RGBColor(255, 127, 14);

/// A colour from blue (0) to red (1) for a spring's relative twist.
fn twist_colour(s: f64) -> RGBColor {
    let s = if s.is_finite() { s.clamp(0.0, 1.0) } else { 1.0 };
    RGBColor((60.0 + 180.0 * s) as u8, (90.0 * (1.0 - s) + 40.0) as u8, (200.0 * (1.0 - s) + 30.0) as u8)
}

/// A world box grown to the plotting area's aspect ratio (equal scales on x and y).
fn fit(b: (f64, f64, f64, f64), pad: f64, px: (u32, u32)) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = b;
    let span = (x1 - x0).max(y1 - y0).max(1e-6);
    x0 -= pad * span;
    x1 += pad * span;
    y0 -= pad * span;
    y1 += pad * span;
    let aspect = f64::from(px.0) / f64::from(px.1.max(1));
    let (w, h) = (x1 - x0, y1 - y0);
    if w / h < aspect {
        let grow = (h * aspect - w) / 2.0;
        (x0 - grow, x1 + grow, y0, y1)
    } else {
        let grow = (w / aspect - h) / 2.0;
        (x0, x1, y0 - grow, y1 + grow)
    }
}

fn grow(b: &mut (f64, f64, f64, f64), p: (f64, f64)) {
    if p.0.is_finite() && p.1.is_finite() {
        *b = (b.0.min(p.0), b.1.max(p.0), b.2.min(p.1), b.3.max(p.1));
    }
}

type Chart<'a, 'b> = ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn arrow(chart: &mut Chart, from: (f64, f64), d: (f64, f64), head: f64, colour: RGBColor) -> Result<()> {
    let len = d.0.hypot(d.1);
    if !(len.is_finite() && len > 1e-12) {
        return Ok(());
    }
    let to = (from.0 + d.0, from.1 + d.1);
    let (ux, uy) = (d.0 / len, d.1 / len);
    let h = head.min(0.5 * len);
    let back = (to.0 - h * ux, to.1 - h * uy);
    let wing = 0.45 * h;
    let style = colour.stroke_width(2);
    chart.draw_series(std::iter::once(PathElement::new(vec![from, back], style))).map_err(draw_err)?;
    chart
        .draw_series(std::iter::once(Polygon::new(
            vec![to, (back.0 - wing * uy, back.1 + wing * ux), (back.0 + wing * uy, back.1 - wing * ux)],
            colour.filled(),
        )))
        .map_err(draw_err)?;
    Ok(())
}

fn draw_err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("drawing the animation: {e}")
}

/// Per-frame header text: two lines under the title.
fn header(root: &DrawingArea<BitMapBackend, Shift>, lines: &[String]) -> Result<()> {
    for (i, l) in lines.iter().enumerate() {
        let font = if i == 0 { ("sans-serif", 15).into_font().style(FontStyle::Bold) } else { ("sans-serif", 12).into_font() };
        root.draw_text(l, &font.color(&BLACK), (8, 5 + 17 * i as i32)).map_err(draw_err)?;
    }
    Ok(())
}

/// Draws the animation of `traj` for `mech` into the GIF `path` (written to a
/// temporary file first, so a failed run leaves no partial GIF).
pub fn animate(traj: &Trajectory, mech: &Mechanism, path: &Path, o: &Options) -> Result<Written> {
    crate::plot::register_fonts();
    let rows = &traj.rows;
    let cols = indices(traj, &mech.columns(), "plant's positions")?;
    let (first, last) = (rows[0][0], rows[rows.len() - 1][0]);
    let t0 = o.from.unwrap_or(first);
    let t1 = o.to.unwrap_or(last);
    if !(t0.is_finite() && t1.is_finite()) || t0 < first || t1 > last || t1 <= t0 {
        bail!("the time window [{t0}, {t1}] must lie inside the trajectory's [{first}, {last}] and not be empty (--from, --to)");
    }
    if rows.len() < 2 {
        bail!("the trajectory has one row: nothing moves");
    }
    let (delay, times, speed) = plan(t0, t1, o)?;
    let head_h = 42u32;
    let (w, h) = (o.width, o.height);
    // plotting area in pixels: the frame minus the header, margins and axis labels
    let (margin, xl, yl) = (6u32, 20u32, 36u32);
    let plot_px = (w.saturating_sub(2 * margin + yl), h.saturating_sub(head_h + 2 * margin + xl));
    let q_at = |t: f64| -> Vec<f64> { cols.iter().map(|&j| sample(rows, j, t)).collect() };
    let q_row = |r: &Vec<f64>| -> Vec<f64> { cols.iter().map(|&j| r[j]).collect() };
    let in_window = |r: &&Vec<f64>| r[0] >= t0 && r[0] <= t1;
    let mode_at = |t: f64| traj.modes.as_ref().map(|m| m[row_at(rows, t)].clone());

    let tmp = path.with_extension("gif.tmp");
    let result = (|| -> Result<()> {
        let root = BitMapBackend::gif(&tmp, (w, h), delay * 10).map_err(draw_err)?.into_drawing_area();
        match mech {
            Mechanism::Ppr { l3, note } => {
                let f_cols = indices(traj, &["Fx".to_string(), "Fy".to_string()], "PPR robot's forces")?;
                let mut b = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
                let mut trace = Vec::new();
                for r in rows.iter().filter(in_window) {
                    let q = q_row(r);
                    let (j, e) = ppr_points(*l3, [q[0], q[1], q[2]]);
                    grow(&mut b, j);
                    grow(&mut b, e);
                    trace.push((r[0], e));
                }
                if !b.0.is_finite() {
                    bail!("the trajectory's positions q1, q2, q3 are not finite in the window");
                }
                let span = (b.1 - b.0).max(b.3 - b.2).max(*l3);
                // the fixed rail of q1 stands left of everything the robot reaches
                let rail_x = b.0 - 0.12 * span;
                let y_low = b.2;
                grow(&mut b, (rail_x, y_low));
                let (x0, x1, y0, y1) = fit(b, 0.08, plot_px);
                let view = (x1 - x0).max(y1 - y0);
                // forces: one linear scale, the largest |F| of the window a quarter of the view
                let fmax = rows
                    .iter()
                    .filter(in_window)
                    .flat_map(|r| f_cols.iter().map(move |&j| r[j].abs()))
                    .filter(|v| v.is_finite())
                    .fold(0.0, f64::max);
                let fscale = if fmax > 0.0 { 0.25 * view / fmax } else { 0.0 };
                // interpolated samples cannot exceed fmax; the clip only guards a non-finite entry
                let fclip = 0.25 * view;
                let px = view / f64::from(plot_px.0.max(plot_px.1));
                for &t in &times {
                    root.fill(&WHITE).map_err(draw_err)?;
                    let (top, body) = root.split_vertically(head_h);
                    let q = q_at(t);
                    let f = [sample(rows, f_cols[0], t), sample(rows, f_cols[1], t)];
                    let mode = mode_at(t).map(|m| format!("   mode {m}")).unwrap_or_default();
                    header(
                        &top,
                        &[
                            format!("{}   t = {t:.2} s{mode}", o.title),
                            format!("{note}; arrows Fx red, Fy green: 1 m = {:.3} N", if fscale > 0.0 { 1.0 / fscale } else { 0.0 }),
                        ],
                    )?;
                    let mut chart = ChartBuilder::on(&body)
                        .margin(margin)
                        .x_label_area_size(xl)
                        .y_label_area_size(yl)
                        .build_cartesian_2d(x0..x1, y0..y1)
                        .map_err(draw_err)?;
                    chart
                        .configure_mesh()
                        .disable_mesh()
                        .x_labels(6)
                        .y_labels(5)
                        .label_style(("sans-serif", 11))
                        .draw()
                        .map_err(draw_err)?;
                    let (joint, ee) = ppr_points(*l3, [q[0], q[1], q[2]]);
                    // rail 1 (fixed, vertical), carriage 1 on it, beam 2 (moves with q1), carriage 2 on the beam
                    chart
                        .draw_series(std::iter::once(PathElement::new(vec![(rail_x, y0), (rail_x, y1)], STEEL.stroke_width(4))))
                        .map_err(draw_err)?;
                    chart
                        .draw_series(std::iter::once(PathElement::new(vec![(rail_x, joint.1), (x1, joint.1)], STEEL.stroke_width(3))))
                        .map_err(draw_err)?;
                    let c = 7.0 * px;
                    chart
                        .draw_series([
                            Rectangle::new([(rail_x - c, joint.1 - c), (rail_x + c, joint.1 + c)], INK.filled()),
                            Rectangle::new([(joint.0 - 1.6 * c, joint.1 - c), (joint.0 + 1.6 * c, joint.1 + c)], INK.filled()),
                        ])
                        .map_err(draw_err)?;
                    let upto: Vec<(f64, f64)> =
                        trace.iter().take_while(|(tr, _)| *tr <= t).map(|(_, p)| *p).chain(std::iter::once(ee)).collect();
                    chart.draw_series(std::iter::once(PathElement::new(upto, TRACE.stroke_width(1)))).map_err(draw_err)?;
                    chart.draw_series(std::iter::once(PathElement::new(vec![joint, ee], LINK.stroke_width(4)))).map_err(draw_err)?;
                    chart
                        .draw_series([Circle::new(joint, 5, WHITE.filled()), Circle::new(joint, 5, INK.stroke_width(2))])
                        .map_err(draw_err)?;
                    chart.draw_series(std::iter::once(Circle::new(ee, 5, LINK.filled()))).map_err(draw_err)?;
                    let clip = |v: f64| (v * fscale).clamp(-fclip, fclip);
                    arrow(&mut chart, ee, (clip(f[0]), 0.0), 9.0 * px, FX)?;
                    arrow(&mut chart, ee, (0.0, clip(f[1])), 9.0 * px, FY)?;
                    root.present().map_err(draw_err)?;
                }
            }
            Mechanism::Arm { lengths, note } => {
                let n = lengths.len();
                let reach: f64 = lengths.iter().sum();
                let mut b = (0.0, 0.0, 0.0, 0.0);
                let mut trace = Vec::new();
                let mut twist_max = 0.0f64;
                for r in rows.iter().filter(in_window) {
                    let q = q_row(r);
                    let p = arm_points(lengths, &q[..n]);
                    for &pt in &p {
                        grow(&mut b, pt);
                    }
                    trace.push((r[0], p[n]));
                    for i in 0..n {
                        twist_max = twist_max.max((q[i] - q[n + i]).abs());
                    }
                }
                // at least a fifth of the reach on each axis, so a small motion is not magnified into a blur
                let (cx, cy) = ((b.0 + b.1) / 2.0, (b.2 + b.3) / 2.0);
                let half = 0.1 * reach;
                let b = (b.0.min(cx - half), b.1.max(cx + half), b.2.min(cy - half), b.3.max(cy + half));
                let rmotor = 0.12 * lengths.iter().copied().fold(f64::INFINITY, f64::min);
                let (x0, x1, y0, y1) = fit(b, 0.05 + rmotor / reach, plot_px);
                let view = (x1 - x0).max(y1 - y0);
                let px = view / f64::from(plot_px.0.max(plot_px.1));
                for &t in &times {
                    root.fill(&WHITE).map_err(draw_err)?;
                    let (top, body) = root.split_vertically(head_h);
                    let q = q_at(t);
                    let twist: Vec<f64> = (0..n).map(|i| q[i] - q[n + i]).collect();
                    let mode = mode_at(t).map(|m| format!("   mode {m}")).unwrap_or_default();
                    header(
                        &top,
                        &[
                            format!("{}   t = {t:.2} s{mode}", o.title),
                            format!(
                                "{note}; q1-q2 (mrad): {}",
                                twist.iter().map(|d| format!("{:.1}", 1e3 * d)).collect::<Vec<_>>().join(", ")
                            ),
                        ],
                    )?;
                    let mut chart = ChartBuilder::on(&body)
                        .margin(margin)
                        .x_label_area_size(xl)
                        .y_label_area_size(yl)
                        .build_cartesian_2d(x0..x1, y0..y1)
                        .map_err(draw_err)?;
                    chart
                        .configure_mesh()
                        .disable_mesh()
                        .x_labels(6)
                        .y_labels(5)
                        .label_style(("sans-serif", 11))
                        .draw()
                        .map_err(draw_err)?;
                    let p = arm_points(lengths, &q[..n]);
                    // ground under the base
                    let g = 10.0 * px;
                    chart
                        .draw_series(std::iter::once(Polygon::new(vec![(0.0, 0.0), (-g, -1.6 * g), (g, -1.6 * g)], STEEL.filled())))
                        .map_err(draw_err)?;
                    let upto: Vec<(f64, f64)> =
                        trace.iter().take_while(|(tr, _)| *tr <= t).map(|(_, p)| *p).chain(std::iter::once(p[n])).collect();
                    chart.draw_series(std::iter::once(PathElement::new(upto, TRACE.stroke_width(1)))).map_err(draw_err)?;
                    for i in 0..n {
                        chart
                            .draw_series(std::iter::once(PathElement::new(vec![p[i], p[i + 1]], LINK.stroke_width(4))))
                            .map_err(draw_err)?;
                    }
                    let mut prev = 0.0;
                    for i in 0..n {
                        let motor = prev + q[n + i];
                        let link = prev + q[i];
                        let s = if twist_max > 0.0 { twist[i].abs() / twist_max } else { 0.0 };
                        let colour = twist_colour(s);
                        let c = p[i];
                        let rpx = (rmotor / px).round().max(4.0) as i32;
                        chart
                            .draw_series([Circle::new(c, rpx, WHITE.filled()), Circle::new(c, rpx, colour.stroke_width(3))])
                            .map_err(draw_err)?;
                        // the torsional spring: a zigzag arc from the rotor's angle to the link's
                        let rs = 1.45 * rmotor;
                        let teeth = 8;
                        let zig: Vec<(f64, f64)> = (0..=2 * teeth)
                            .map(|k| {
                                let a = motor + (link - motor) * k as f64 / (2 * teeth) as f64;
                                let rr = if k % 2 == 1 { rs * 1.12 } else { rs * 0.88 };
                                (c.0 + rr * a.cos(), c.1 + rr * a.sin())
                            })
                            .collect();
                        chart.draw_series(std::iter::once(PathElement::new(zig, colour.stroke_width(2)))).map_err(draw_err)?;
                        // the rotor's angle: a marker from the centre to the rim
                        let rim = (c.0 + rmotor * motor.cos(), c.1 + rmotor * motor.sin());
                        chart.draw_series(std::iter::once(PathElement::new(vec![c, rim], MOTOR.stroke_width(3)))).map_err(draw_err)?;
                        prev = link;
                    }
                    chart.draw_series(std::iter::once(Circle::new(p[n], 4, INK.filled()))).map_err(draw_err)?;
                    root.present().map_err(draw_err)?;
                }
            }
        }
        Ok(())
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write `{}`", path.display()))?;
    let bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    Ok(Written { frames: times.len(), fps: 100.0 / f64::from(delay), speed, bytes })
}

/// `nrfl animate`: the mechanism of `scenario`'s plant (or the one the CSV's
/// columns name) along the trajectory CSV.
pub fn animate_file(csv: &Path, scenario: Option<&Path>, out: &Path, o: &Options) -> Result<Written> {
    let (mech, title) = match scenario {
        Some(s) => {
            let table = crate::scenario::load_table(s, &[])?;
            let plant_table = table.get("plant").cloned().ok_or_else(|| anyhow!("`{}` has no [plant] table", s.display()))?;
            let plant: Box<dyn Plant> = plant_table
                .try_into()
                .map_err(|e: toml::de::Error| anyhow!("plant: {}", e.to_string().split_whitespace().collect::<Vec<_>>().join(" ")))?;
            plant.validate().map_err(|e| anyhow!("{e}"))?;
            let name = table.get("name").and_then(|v| v.as_str()).map(String::from);
            (mechanism(plant.as_ref())?, name.unwrap_or_else(|| stem(s)))
        }
        None => {
            let mut r = csv::ReaderBuilder::new().from_path(csv).with_context(|| format!("cannot read trajectory `{}`", csv.display()))?;
            let header: Vec<String> =
                r.headers().with_context(|| format!("`{}`: no CSV header", csv.display()))?.iter().map(String::from).collect();
            (mechanism_from_header(&header)?, stem(csv))
        }
    };
    let traj = read_trajectory(csv)?;
    let o = Options { title: if o.title.is_empty() { title } else { o.title.clone() }, ..o.clone() };
    animate(&traj, &mech, out, &o)
}

fn stem(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nrfl_core::mechanics::MechanicsOf;

    /// The drawn end effector is the model's: the Jacobian of
    /// [`ppr_points`] (central differences) equals $J$, read from the
    /// model's input map $B = J^T$ of (30).
    #[test]
    fn ppr_end_effector_matches_the_model_jacobian() {
        let robot = nrfl_models::PprRobot { l3: 1.7, ..Default::default() };
        for q in [[0.3, -1.2, 0.4], [5.0, 0.0, 2.5], [-2.0, 3.0, -1.3]] {
            let mut b = [0.0; 6];
            MechanicsOf::<f64>::input_map(&robot, &q, &mut b);
            let h = 1e-6;
            for i in 0..3 {
                let (mut qp, mut qm) = (q, q);
                qp[i] += h;
                qm[i] -= h;
                let (ep, em) = (ppr_points(robot.l3, qp).1, ppr_points(robot.l3, qm).1);
                let d = ((ep.0 - em.0) / (2.0 * h), (ep.1 - em.1) / (2.0 * h));
                // central differences of sin/cos with h = 1e-6: error ~ h^2 l3 + rounding 1e-16/h ~ 1e-10
                assert!(
                    (d.0 - b[2 * i]).abs() < 1e-8 && (d.1 - b[2 * i + 1]).abs() < 1e-8,
                    "q = {q:?}, dq{}: drawn {d:?}, model ({}, {})",
                    i + 1,
                    b[2 * i],
                    b[2 * i + 1]
                );
            }
        }
    }

    /// The drawn joints are the model's: with unloaded springs the potential
    /// of the planar arm is $g\sum_k m_k y_k$ over the drawn tips $y_k$; a
    /// quarter turn of the base ($q_{1,1} - \pi/2$) turns $x_k$ into $-y_k$.
    /// Masses close to unit vectors pin every tip separately.
    #[test]
    fn arm_joints_match_the_model_potential() {
        use nrfl_models::energy::EnergiesOf;
        let lengths = [0.6, 0.5, 0.4];
        let q1 = [0.3, -1.1, 2.0];
        let p = arm_points(&lengths, &q1);
        let g = 9.81;
        for k in 0..3 {
            let masses: Vec<f64> = (0..3).map(|i| if i == k { 1.0 } else { 1e-3 }).collect();
            let arm = nrfl_models::FlexJoint::planar_with_rotors(&masses, &lengths, &[0.0; 3], &[0.1; 3], &[100.0; 3], g);
            let v = |q1: [f64; 3]| {
                let q: Vec<f64> = q1.iter().chain(q1.iter()).copied().collect();
                EnergiesOf::<f64>::potential(&arm, &q)
            };
            let drawn_y: f64 = (0..3).map(|i| g * masses[i] * p[i + 1].1).sum();
            let drawn_x: f64 = (0..3).map(|i| -g * masses[i] * p[i + 1].0).sum();
            let turned = [q1[0] - std::f64::consts::FRAC_PI_2, q1[1], q1[2]];
            // the same sums in another order: rounding only
            assert!((v(q1) - drawn_y).abs() < 1e-12, "tip y, k = {k}: model {} drawn {drawn_y}", v(q1));
            assert!((v(turned) - drawn_x).abs() < 1e-12, "tip x, k = {k}: model {} drawn {drawn_x}", v(turned));
        }
    }

    #[test]
    fn plan_covers_the_window_at_the_gif_rate() {
        let o = Options { fps: 15.0, speed: 2.0, max_frames: 1000, ..Default::default() };
        let (delay, times, speed) = plan(0.0, 10.0, &o).unwrap();
        // 100/15 = 6.67 rounds to 7/100 s; 2 x 0.07 = 0.14 s of simulation per frame
        assert_eq!((delay, speed), (7, 2.0));
        assert_eq!(times.len(), 72); // 0, 0.14, ..., 9.94
        assert!((times[71] - 9.94).abs() < 1e-12);
        // the cap speeds the animation up instead of dropping its end
        let capped = Options { max_frames: 11, ..o };
        let (_, times, speed) = plan(0.0, 10.0, &capped).unwrap();
        assert_eq!(times.len(), 11);
        assert!((times[10] - 10.0).abs() < 1e-9 && speed > 2.0);
        for bad in [
            Options { fps: 0.0, ..Default::default() },
            Options { fps: 60.0, ..Default::default() },
            Options { speed: -1.0, ..Default::default() },
        ] {
            assert!(plan(0.0, 1.0, &bad).is_err());
        }
    }

    #[test]
    fn sampling_interpolates_and_skips_undefined() {
        let rows = vec![vec![0.0, 1.0, 5.0], vec![1.0, 3.0, f64::NAN], vec![2.0, 5.0, 7.0]];
        assert_eq!(sample(&rows, 1, 0.5), 2.0);
        assert_eq!(sample(&rows, 1, 2.5), 5.0);
        assert_eq!(sample(&rows, 2, 0.5), 5.0);
        assert_eq!(row_at(&rows, 1.5), 1);
    }

    #[test]
    fn sizes_parse() {
        assert_eq!(parse_size("480x360").unwrap(), (480, 360));
        for bad in ["480", "10x10", "ax3", "480x99999"] {
            assert!(parse_size(bad).is_err(), "{bad}");
        }
    }
}
