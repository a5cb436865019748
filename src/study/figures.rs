//! The study's figures (PNG, drawn with plotters): the KITTI error per segment length per
//! model, as the KITTI devkit and rpg_trajectory_evaluation plot it; the hard and soft masks'
//! selection rates against rotation and translation per modality (the paper's figure); their
//! rates per degradation type against clean pairs; top-down trajectories against the ground
//! truth. Written beside study.md by `study` and `study merge`.

use super::{StudyError, StudyResult, StudyRun};
use crate::model::Task;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Line colours, one per model (the recordings' palette).
fn colour(i: usize) -> RGBColor {
    let c = crate::record::COLOURS[i % crate::record::COLOURS.len()];
    RGBColor(c[0], c[1], c[2])
}

/// `c` moved towards white by `amount` (0: `c`, 1: white).
fn lighter(c: RGBColor, amount: f64) -> RGBColor {
    let up = |v: u8| (v as f64 + (255.0 - v as f64) * amount).round() as u8;
    RGBColor(up(c.0), up(c.1), up(c.2))
}

/// Which of `groups` holds model `i`, and its place in that group (the replica's rank).
fn rank_in(groups: &[(String, Vec<usize>)], i: usize) -> Option<(usize, usize)> {
    groups
        .iter()
        .enumerate()
        .find_map(|(g, (_, models))| Some((g, models.iter().position(|&m| m == i)?)))
}

/// The font plotters draws text with: egui's Ubuntu Light, registered once.
fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // Registering a valid TTF cannot fail; a failure leaves text undrawn, not a panic.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            epaint_default_fonts::UBUNTU_LIGHT,
        );
    });
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// Draws `(w, h)` pixels with `draw` and writes them to `path` as PNG (via a temporary file).
fn png(
    path: &Path,
    (w, h): (u32, u32),
    draw: impl FnOnce(&Area) -> DrawResult,
) -> Result<(), StudyError> {
    register_font();
    let fail = |message: String| StudyError::Figure {
        path: path.to_path_buf(),
        message,
    };
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
        draw(&root).map_err(|e| fail(e.to_string()))?;
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| fail("buffer size".into()))?;
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| fail(e.to_string()))?;
    crate::atomic_file::write_bytes(path, &bytes).map_err(|source| StudyError::Write {
        path: path.to_path_buf(),
        source,
    })
}

type Chart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// A labelled line (with its points marked when `points`), and its legend entry.
fn labelled_line<'a, 'b: 'a>(
    chart: &mut Chart<'a, 'b>,
    pts: Vec<(f64, f64)>,
    style: ShapeStyle,
    label: String,
    points: bool,
) -> DrawResult {
    chart
        .draw_series(LineSeries::new(pts.clone(), style))?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    if points {
        chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, style.color.filled())))?;
    }
    Ok(())
}

/// The legend box of a chart's labelled series.
fn legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> DrawResult {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// Range of `values` with a margin, `(lo, hi)`; `(0, 1)` for none.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6);
    (lo - pad, hi + pad)
}

impl StudyResult {
    fn clean_runs(&self) -> impl Iterator<Item = &StudyRun> {
        self.runs.iter().filter(|r| r.test_set == "clean")
    }

    /// Writes the figures this study has data for into `dir`; returns their paths.
    pub fn write_figures(&self, dir: &Path) -> Result<Vec<PathBuf>, StudyError> {
        std::fs::create_dir_all(dir).map_err(|source| StudyError::Write {
            path: dir.to_path_buf(),
            source,
        })?;
        let mut written = Vec::new();
        let mut emit = |name: &str, size, f: &dyn Fn(&Area) -> DrawResult| {
            let path = dir.join(name);
            png(&path, size, f)?;
            written.push(path);
            Ok::<(), StudyError>(())
        };
        if self.task != Task::Reloc
            && self
                .clean_runs()
                .any(|r| r.models.iter().any(|m| !m.segment_errors.is_empty()))
        {
            emit("segment_errors.png", (900, 600), &|a| {
                self.draw_segment_errors(a)
            })?;
        }
        let masked = self.masked();
        if !masked.is_empty()
            && self
                .clean_runs()
                .any(|r| masked.iter().any(|&i| r.models[i].motion.is_some()))
        {
            emit("rates_vs_motion.png", (1200, 500), &|a| {
                self.draw_rates_vs_motion(a, &masked)
            })?;
        }
        if !masked.is_empty()
            && self.runs.iter().any(|r| {
                masked
                    .iter()
                    .any(|&i| r.models[i].rates_by_degradation.len() > 1)
            })
        {
            emit("rates_by_degradation.png", (1200, 520), &|a| {
                self.draw_rates_by_degradation(a, &masked)
            })?;
        }
        if self.clean_runs().any(|r| !r.ground_truth_xy.is_empty()) {
            emit("trajectories.png", (800, 800), &|a| {
                self.draw_trajectories(a)
            })?;
        }
        Ok(written)
    }

    /// t_rel per segment length, each model's mean over the clean runs.
    fn draw_segment_errors(&self, root: &Area) -> DrawResult {
        let mut series: Vec<(usize, Vec<(f64, f64)>)> = Vec::new();
        for i in 0..self.models.len() {
            let mut by_len: std::collections::BTreeMap<i64, (f64, f64, usize)> = Default::default();
            for r in self.clean_runs() {
                for &(len, t, _) in &r.models[i].segment_errors {
                    let e = by_len.entry(len.round() as i64).or_insert((len, 0.0, 0));
                    e.1 += t;
                    e.2 += 1;
                }
            }
            let pts: Vec<(f64, f64)> = by_len
                .values()
                .map(|(l, s, n)| (*l, s / *n as f64))
                .collect();
            if !pts.is_empty() {
                series.push((i, pts));
            }
        }
        let (x0, x1) = range(series.iter().flat_map(|(_, p)| p.iter().map(|q| q.0)));
        let (_, y1) = range(series.iter().flat_map(|(_, p)| p.iter().map(|q| q.1)));
        let mut chart = ChartBuilder::on(root)
            .caption(
                "KITTI translation error per segment length (clean)",
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1, 0.0..y1)?;
        chart
            .configure_mesh()
            .x_desc("segment length (m)")
            .y_desc("t_rel (%)")
            .draw()?;
        for (i, pts) in series {
            let name = self.models[i].model.name.clone();
            let style = self.model_colour(i).stroke_width(2);
            labelled_line(&mut chart, pts, style, name, true)?;
        }
        legend(&mut chart)
    }

    /// Selection rate per bin of rotation and of translation per frame, per masked model and
    /// modality, averaged over the clean runs.
    fn draw_rates_vs_motion(&self, root: &Area, masked: &[usize]) -> DrawResult {
        let panels = root.split_evenly((1, 2));
        for (panel, kind) in panels.iter().zip(["rotation", "translation"]) {
            let mut series = Vec::new();
            for (k, &i) in masked.iter().enumerate() {
                let curves: Vec<&crate::analysis::masks::BinnedCurve> = self
                    .clean_runs()
                    .filter_map(|r| r.models[i].motion.as_ref())
                    .map(|m| {
                        if kind == "rotation" {
                            &m.by_rotation
                        } else {
                            &m.by_translation
                        }
                    })
                    .collect();
                let Some(first) = curves.first() else {
                    continue;
                };
                for (md, name) in self.models[i].model.modalities.iter().enumerate() {
                    let pts: Vec<(f64, f64)> = first
                        .bin_lo
                        .iter()
                        .enumerate()
                        .filter_map(|(b, lo)| {
                            let vals: Vec<f64> = curves
                                .iter()
                                .filter_map(|c| c.rates.get(md)?.get(b).copied().flatten())
                                .collect();
                            (!vals.is_empty())
                                .then(|| (*lo, vals.iter().sum::<f64>() / vals.len() as f64))
                        })
                        .collect();
                    series.push((k, md, format!("{} {name}", self.models[i].model.name), pts));
                }
            }
            let (x0, x1) = range(series.iter().flat_map(|s| s.3.iter().map(|p| p.0)));
            let unit = if kind == "rotation" {
                "rotation per frame (deg)"
            } else {
                "translation per frame (m)"
            };
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!("selection rate against {kind} (clean)"),
                    ("sans-serif", 20),
                )
                .margin(15)
                .x_label_area_size(40)
                .y_label_area_size(50)
                .build_cartesian_2d(x0..x1, 0.0..1.0)?;
            chart
                .configure_mesh()
                .x_desc(unit)
                .y_desc("selection rate")
                .draw()?;
            for (k, md, label, pts) in series {
                let style = self.masked_colour(masked[k], md).stroke_width(2);
                labelled_line(&mut chart, pts, style, label, true)?;
            }
            legend(&mut chart)?;
        }
        Ok(())
    }

    /// Mean selection rate on the pairs where each degradation type was active and on clean
    /// pairs, per masked model and modality, over every run.
    fn draw_rates_by_degradation(&self, root: &Area, masked: &[usize]) -> DrawResult {
        let mut keys: Vec<String> = self
            .runs
            .iter()
            .flat_map(|r| {
                masked
                    .iter()
                    .flat_map(move |&i| r.models[i].rates_by_degradation.keys().cloned())
            })
            .collect();
        keys.sort();
        keys.dedup();
        if let Some(p) = keys.iter().position(|k| k == "clean") {
            let clean = keys.remove(p);
            keys.insert(0, clean);
        }
        let mut chart = ChartBuilder::on(root)
            .caption(
                "selection rate per degradation type (pairs where it was active)",
                ("sans-serif", 20),
            )
            .margin(15)
            .x_label_area_size(70)
            .y_label_area_size(50)
            .build_cartesian_2d(-0.5f64..(keys.len() as f64 - 0.5), 0.0..1.0)?;
        let labels = keys.clone();
        chart
            .configure_mesh()
            .x_labels(keys.len())
            .x_label_formatter(&move |x| {
                let k = x.round();
                if (x - k).abs() < 1e-6 && k >= 0.0 {
                    labels.get(k as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .y_desc("selection rate")
            .draw()?;
        for &i in masked {
            for (md, name) in self.models[i].model.modalities.iter().enumerate() {
                let c = self.masked_colour(i, md);
                let pts: Vec<(f64, f64)> = keys
                    .iter()
                    .enumerate()
                    .filter_map(|(x, key)| {
                        let vals: Vec<f64> = self
                            .runs
                            .iter()
                            .filter_map(|r| {
                                r.models[i]
                                    .rates_by_degradation
                                    .get(key)?
                                    .rates
                                    .get(md)
                                    .copied()
                            })
                            .collect();
                        (!vals.is_empty())
                            .then(|| (x as f64, vals.iter().sum::<f64>() / vals.len() as f64))
                    })
                    .collect();
                chart
                    .draw_series(pts.iter().map(|&p| Circle::new(p, 5, c.filled())))?
                    .label(format!("{} {name}", self.models[i].model.name))
                    .legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
                chart.draw_series(LineSeries::new(pts, c.mix(0.4)))?;
            }
        }
        legend(&mut chart)
    }

    /// Model `i`'s line colour: one colour per strategy, its training-seed replicas lighter.
    fn model_colour(&self, i: usize) -> RGBColor {
        match rank_in(&self.strategies(), i) {
            Some((s, replica)) => lighter(colour(s), 0.3 * replica as f64),
            None => colour(i),
        }
    }

    /// Masked model `i`'s colour for modality `md`: a colour per masked strategy and
    /// modality, the strategy's training-seed replicas lighter.
    fn masked_colour(&self, i: usize, md: usize) -> RGBColor {
        let masked: Vec<(String, Vec<usize>)> = self
            .strategies()
            .into_iter()
            .filter(|(_, models)| models.iter().all(|&m| self.models[m].model.masked))
            .collect();
        match rank_in(&masked, i) {
            Some((s, replica)) => lighter(colour(s * 2 + md), 0.3 * replica as f64),
            None => colour(i * 2 + md),
        }
    }

    /// The first clean run's trajectories from above against the ground truth.
    fn draw_trajectories(&self, root: &Area) -> DrawResult {
        let Some(run) = self.clean_runs().find(|r| !r.ground_truth_xy.is_empty()) else {
            return Ok(());
        };
        let all = || {
            run.ground_truth_xy
                .iter()
                .chain(run.models.iter().flat_map(|m| m.trajectory_xy.iter()))
        };
        let (x0, x1) = range(all().map(|p| p[0] as f64));
        let (y0, y1) = range(all().map(|p| p[1] as f64));
        // Equal scales on both axes.
        let half = ((x1 - x0).max(y1 - y0)) / 2.0;
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "trajectories from above (clean): {}",
                    super::drives::drive_label(&run.sequence)
                ),
                ("sans-serif", 16),
            )
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d((cx - half)..(cx + half), (cy - half)..(cy + half))?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .draw()?;
        let xy = |v: &[[f32; 2]]| {
            v.iter()
                .map(|p| (p[0] as f64, p[1] as f64))
                .collect::<Vec<_>>()
        };
        let truth = xy(&run.ground_truth_xy);
        labelled_line(
            &mut chart,
            truth,
            BLACK.stroke_width(3),
            "ground truth".into(),
            false,
        )?;
        for (i, m) in run.models.iter().enumerate() {
            if m.trajectory_xy.is_empty() {
                continue;
            }
            let (pts, name) = (xy(&m.trajectory_xy), self.models[i].model.name.clone());
            let style = self.model_colour(i).stroke_width(2);
            labelled_line(&mut chart, pts, style, name, false)?;
        }
        legend(&mut chart)
    }
}
