//! `--map`: the outcome map of a sweep. For a 2-D slice of the state space:
//! outcomes as colours with the boundaries of D and W (from the controller's
//! certificate, decided analytically on a fine grid) drawn over them. For one
//! varied parameter: the basin fraction against it, with Wilson intervals.

use std::path::Path;

use anyhow::{Result, anyhow, bail};
use nrfl_sim::montecarlo::{Summary as SweepSummary, Z95, wilson_interval};
use plotters::prelude::*;

use crate::sweep::Sweep;

fn outcome_color(o: &str) -> RGBColor {
    match o {
        "converged" => RGBColor(44, 160, 44),
        "singular" => RGBColor(214, 39, 40),
        "horizon" | "step_limit" => RGBColor(255, 187, 120),
        "left_domain" => RGBColor(148, 103, 189),
        "input_limit" => RGBColor(227, 119, 194),
        "non_finite" | "solver_failure" => RGBColor(60, 60, 60),
        "switch_limit" | "chattering" => RGBColor(23, 190, 207),
        _ => RGBColor(150, 150, 150),
    }
}

/// Points of a slice, each one's outcome class, and the class names.
type Points = (Vec<[f64; 2]>, Vec<u8>, Vec<String>);

/// The varied values and the outcome of every row, read back from the samples
/// file (24 bytes and an outcome index per row).
fn read_points(samples: &Path, d: usize) -> Result<Points> {
    use std::io::BufRead;
    let f = std::fs::File::open(samples)?;
    let mut names: Vec<String> = Vec::new();
    let (mut pts, mut cls) = (Vec::new(), Vec::new());
    for line in std::io::BufReader::new(f).lines().skip(1) {
        let line = line?;
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() < 2 + d {
            continue;
        }
        let v0: f64 = fields[1].parse().unwrap_or(f64::NAN);
        let v1: f64 = if d > 1 { fields[2].parse().unwrap_or(f64::NAN) } else { 0.0 };
        let o = fields[1 + d];
        let k = match names.iter().position(|n| n == o) {
            Some(k) => k,
            None => {
                names.push(o.to_string());
                names.len() - 1
            }
        };
        pts.push([v0, v1]);
        cls.push(k as u8);
    }
    Ok((pts, cls, names))
}

/// The plotted range of a varied coordinate over `[lo, hi]`: the box itself,
/// or a small interval around a degenerate (or numerically degenerate) one.
/// A box whose width overflows f64 cannot be drawn (the chart's tick search
/// would not end): refused, before the sweep runs, by [`check_axes`].
pub fn axis_range(name: &str, lo: f64, hi: f64) -> Result<std::ops::Range<f64>> {
    let scale = lo.abs().max(hi.abs()).max(1.0);
    // below ~1e-12 of the magnitude, tick labels cannot tell the values apart
    let (lo, hi) = if hi - lo > 1e-12 * scale {
        (lo, hi)
    } else {
        let (c, pad) = (0.5 * lo + 0.5 * hi, 0.5f64.max(1e-6 * scale));
        (c - pad, c + pad)
    };
    if !(hi - lo).is_finite() {
        bail!("--map: `{name}` spans [{lo:e}, {hi:e}], wider than an f64 can hold; map a narrower box");
    }
    Ok(lo..hi)
}

/// Checks before a sweep runs that its map can be drawn.
pub fn check_axes(names: &[String], lower: &[f64], upper: &[f64]) -> Result<()> {
    if !(1..=2).contains(&names.len()) {
        bail!("--map draws 1 or 2 varied coordinates; this sweep varies {}", names.len());
    }
    for k in 0..names.len() {
        axis_range(&names[k], lower[k], upper[k])?;
    }
    Ok(())
}

pub fn draw_map(path: &Path, sw: &Sweep, samples: &Path, summary: &SweepSummary) -> Result<()> {
    crate::plot::register_fonts();
    let d = sw.spec.vary.len();
    let (points, classes, outcome_names) = read_points(samples, d)?;
    let err = |e: &dyn std::fmt::Display| anyhow!("drawing `{}`: {e}", path.display());
    match d {
        2 => {
            let states = sw.targets_are_states();
            let root = BitMapBackend::new(path, (1000, 900)).into_drawing_area();
            root.fill(&WHITE).map_err(|e| err(&e))?;
            let (lo, hi) = (&sw.spec.lower, &sw.spec.upper);
            let (rx, ry) = (axis_range(&sw.spec.vary[0], lo[0], hi[0])?, axis_range(&sw.spec.vary[1], lo[1], hi[1])?);
            let title = format!(
                "{}: {} samples, basin {:.1}% [{:.1}, {:.1}]",
                sw.base().name,
                summary.n,
                100.0 * summary.basin_fraction,
                100.0 * summary.basin_wilson95.0,
                100.0 * summary.basin_wilson95.1
            );
            let mut chart = ChartBuilder::on(&root)
                .caption(title, ("sans-serif", 22))
                .margin(15)
                .x_label_area_size(45)
                .y_label_area_size(60)
                .build_cartesian_2d(rx, ry)
                .map_err(|e| err(&e))?;
            chart
                .configure_mesh()
                .x_desc(&sw.spec.vary[0])
                .y_desc(&sw.spec.vary[1])
                .label_style(("sans-serif", 15))
                .axis_desc_style(("sans-serif", 18))
                .draw()
                .map_err(|e| err(&e))?;
            let size = if points.len() > 40_000 {
                1
            } else if points.len() > 5_000 {
                2
            } else {
                4
            };
            for (k, name) in outcome_names.iter().enumerate() {
                let c = outcome_color(name);
                let pts: Vec<(f64, f64)> =
                    points.iter().zip(&classes).filter(|(_, c)| **c as usize == k).map(|(p, _)| (p[0], p[1])).collect();
                chart
                    .draw_series(pts.iter().map(|&p| Circle::new(p, size, c.filled())))
                    .map_err(|e| err(&e))?
                    .label(name.as_str())
                    .legend(move |(x, y)| Circle::new((x + 8, y), 5, c.filled()));
            }
            // D and W boundaries, decided analytically on a fine grid of the slice
            if let (Some(i), Some(j)) = (states[0], states[1]) {
                let base = sw.base();
                if let Some(cert) = base.controller.certificate() {
                    let g = 300usize;
                    let names = cert.sets();
                    let k = names.len();
                    let mut inside = vec![vec![false; g * g]; k];
                    let mut buf = vec![false; k];
                    let mut x = base.x0.clone();
                    for b in 0..g {
                        for a in 0..g {
                            x[i] = lo[0] + (hi[0] - lo[0]) * a as f64 / (g - 1) as f64;
                            x[j] = lo[1] + (hi[1] - lo[1]) * b as f64 / (g - 1) as f64;
                            cert.contains(&x, &mut buf);
                            for s in 0..k {
                                inside[s][a + g * b] = buf[s];
                            }
                        }
                    }
                    // the last (largest) set first, in black; then blue, orange, ...
                    let palette = [RGBColor(0, 0, 0), RGBColor(30, 60, 220), RGBColor(230, 120, 20), RGBColor(200, 0, 160)];
                    let labels: Vec<String> = names.iter().map(|n| format!("boundary of {n}")).collect();
                    for (c, s) in (0..k).rev().enumerate() {
                        let (set, color, label) = (&inside[s], palette[c % palette.len()], labels[s].as_str());
                        let mut pts = Vec::new();
                        for b in 0..g {
                            for a in 0..g {
                                let v = set[a + g * b];
                                let edge = (a + 1 < g && set[a + 1 + g * b] != v) || (b + 1 < g && set[a + g * (b + 1)] != v);
                                if edge {
                                    pts.push((
                                        lo[0] + (hi[0] - lo[0]) * (a as f64 + 0.5) / (g - 1) as f64,
                                        lo[1] + (hi[1] - lo[1]) * (b as f64 + 0.5) / (g - 1) as f64,
                                    ));
                                }
                            }
                        }
                        chart
                            .draw_series(pts.iter().map(|&p| Circle::new(p, 1, color.filled())))
                            .map_err(|e| err(&e))?
                            .label(label)
                            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(3)));
                    }
                }
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 16))
                .draw()
                .map_err(|e| err(&e))?;
            root.present().map_err(|e| err(&e))?;
        }
        1 => {
            let (lo, hi) = (sw.spec.lower[0], sw.spec.upper[0]);
            let range = axis_range(&sw.spec.vary[0], lo, hi)?;
            let bins = (points.len() / 20).clamp(1, 40);
            let mut k = vec![0u64; bins];
            let mut n = vec![0u64; bins];
            let converged = outcome_names.iter().position(|o| o == "converged");
            for (p, c) in points.iter().zip(&classes) {
                let v = p[0];
                let b = if hi > lo { (((v - lo) / (hi - lo)) * bins as f64).floor() as usize } else { 0 }.min(bins - 1);
                n[b] += 1;
                if Some(*c as usize) == converged {
                    k[b] += 1;
                }
            }
            let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
            root.fill(&WHITE).map_err(|e| err(&e))?;
            let mut chart = ChartBuilder::on(&root)
                .caption(
                    format!("{}: basin fraction against {} ({} samples)", sw.base().name, sw.spec.vary[0], points.len()),
                    ("sans-serif", 22),
                )
                .margin(15)
                .x_label_area_size(45)
                .y_label_area_size(60)
                .build_cartesian_2d(range, 0.0..1.05)
                .map_err(|e| err(&e))?;
            chart
                .configure_mesh()
                .x_desc(&sw.spec.vary[0])
                .y_desc("basin fraction (95% Wilson)")
                .label_style(("sans-serif", 15))
                .axis_desc_style(("sans-serif", 18))
                .draw()
                .map_err(|e| err(&e))?;
            let centre = |b: usize| lo + (hi - lo) * (b as f64 + 0.5) / bins as f64;
            let pts: Vec<(f64, f64)> = (0..bins).filter(|&b| n[b] > 0).map(|b| (centre(b), k[b] as f64 / n[b] as f64)).collect();
            chart.draw_series(LineSeries::new(pts.clone(), BLUE.stroke_width(2))).map_err(|e| err(&e))?;
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, BLUE.filled()))).map_err(|e| err(&e))?;
            for b in (0..bins).filter(|&b| n[b] > 0) {
                let (l, h) = wilson_interval(k[b], n[b], Z95);
                chart.draw_series(LineSeries::new(vec![(centre(b), l), (centre(b), h)], BLACK)).map_err(|e| err(&e))?;
            }
            root.present().map_err(|e| err(&e))?;
        }
        _ => bail!("--map draws 1 or 2 varied coordinates; this sweep varies {d}"),
    }
    Ok(())
}
