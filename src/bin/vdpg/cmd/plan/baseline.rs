//! `vdpg plan --compare` / `--baseline-gcode`: the standard-slicer
//! baseline (`vdpg::baseline`) on the planned layers, its figures and
//! G-code, and the "field-aligned vs standard" table.

use anyhow::{anyhow, Context, Result};
use serde_json::json;
use vdpg::baseline::{self, Baseline, BaselineOptions};
use vdpg::gcode::emit::{self, EmitError, EmitOptions, EmitReport, Emitted};
use vdpg::metrics::{self, MetricsConfig, PlanMetrics};
use vdpg::order::{self, OrderOptions};
use vdpg::{OrientationField, PlanParams, Vec3};

/// The baseline of a plan and what was computed from it.
pub(crate) struct Compared {
    pub baseline: Baseline,
    pub spacing: f64,
    pub metrics: Option<PlanMetrics>,
    pub emitted: std::result::Result<Emitted, EmitError>,
}

/// Rectilinear roads (width `d_sep`, spacing `spacing` or `d_sep`, inset
/// `d_sep/2`, ±45°) on
/// the Zs of the plan's layers; metrics when `with_metrics`; G-code with
/// the same printer, road width and height as the plan's.
pub(crate) fn build(
    field: &OrientationField,
    plan_paths: &[Vec<Vec3>],
    params: &PlanParams,
    metrics_cfg: &MetricsConfig,
    emit_options: &EmitOptions,
    with_metrics: bool,
    spacing: Option<f64>,
) -> Result<Compared> {
    let layers = order::order(
        plan_paths,
        &OrderOptions {
            improve: false,
            ..Default::default()
        },
    )
    .context("the baseline takes the plan's layers, and the plan is not a stack of flat layers")?;
    let zs: Vec<f64> = layers.layers.iter().map(|l| l.z).collect();
    if zs.is_empty() {
        return Err(anyhow!("the plan has no layers to lay a baseline in"));
    }
    let mut opts = BaselineOptions::for_road(params.d_sep());
    if let Some(s) = spacing {
        opts.spacing = s;
    }
    let base = baseline::rectilinear(field, &zs, &opts)
        .context("building the rectilinear baseline (--baseline-spacing)")?;
    let metrics = if with_metrics {
        Some(
            metrics::compute(field, &base.paths, metrics_cfg)
                .context("computing the baseline's metrics")?,
        )
    } else {
        None
    };
    let emitted = emit::emit(&base.paths, emit_options);
    Ok(Compared {
        baseline: base,
        spacing: opts.spacing,
        metrics,
        emitted,
    })
}

/// The baseline's part of the summary JSON.
pub(crate) fn summary_json(c: &Compared) -> serde_json::Value {
    json!({
        "kind": "rectilinear, width d_sep, inset d_sep/2, +45/-45 degrees",
        "spacing": c.spacing,
        "layers": c.baseline.layers.iter().map(|l| json!({
            "z": l.z, "angle_deg": l.angle_deg, "roads": l.roads,
        })).collect::<Vec<_>>(),
        "metrics": c.metrics,
        "gcode": match &c.emitted {
            Ok(e) => json!({
                "layers": e.report.layers,
                "travel": e.report.travel.length,
                "retractions": e.report.retractions,
                "print_time_seconds": e.report.print_time,
                "filament_length": e.report.filament_length,
            }),
            Err(e) => json!({ "refused": format!("{e:#}") }),
        },
    })
}

/// Prints the "field-aligned vs standard" table.
pub(crate) fn print_table(
    plan: &PlanMetrics,
    plan_gcode: Option<&EmitReport>,
    c: &Compared,
    layers: usize,
) {
    let Some(base) = &c.metrics else {
        return;
    };
    let base_gcode = c.emitted.as_ref().ok().map(|e| &e.report);
    println!(
        "  field-aligned vs standard (rectilinear ±45° at {:.3} mm, same {layers} layers, road width and printer):",
        c.spacing
    );
    println!(
        "    {:<28} {:>14} {:>14}",
        "", "field-aligned", "rectilinear"
    );
    let row = |name: &str, a: String, b: String| println!("    {name:<28} {a:>14} {b:>14}");
    let pct = |v: f64| format!("{:.2} %", v * 100.0);
    let opt = |v: Option<f64>, unit: &str| {
        v.map_or_else(|| "n/a".to_owned(), |v| format!("{v:.4}{unit}"))
    };
    let opt2 = |v: Option<f64>| v.map_or_else(|| "n/a".to_owned(), |v| format!("{v:.2}"));
    row(
        "paths",
        plan.path_count.to_string(),
        base.path_count.to_string(),
    );
    row(
        "total length (mm)",
        format!("{:.1}", plan.total_length),
        format!("{:.1}", base.total_length),
    );
    row(
        "coverage",
        pct(plan.ratios.coverage),
        pct(base.ratios.coverage),
    );
    row(
        "overlap",
        pct(plan.ratios.overlap),
        pct(base.ratios.overlap),
    );
    row(
        "over-deposition",
        pct(plan.ratios.over_deposition),
        pct(base.ratios.over_deposition),
    );
    row(
        "outside solid (mm³)",
        format!("{:.1}", plan.outside_solid_volume),
        format!("{:.1}", base.outside_solid_volume),
    );
    row(
        "min spacing (mm)",
        opt(plan.spacing.min, ""),
        opt(base.spacing.min, ""),
    );
    row(
        "alignment error (°)",
        opt2(plan.alignment_error_deg),
        opt2(base.alignment_error_deg),
    );
    let share = |v: Option<f64>| v.map_or_else(|| "n/a".to_owned(), pct);
    row(
        "road within 10° of the field",
        share(plan.alignment_within_10deg),
        share(base.alignment_within_10deg),
    );
    let g = |r: Option<&EmitReport>, f: &dyn Fn(&EmitReport) -> String| {
        r.map_or_else(|| "no G-code".to_owned(), f)
    };
    row(
        "travel (mm)",
        g(plan_gcode, &|r| format!("{:.1}", r.travel.length)),
        g(base_gcode, &|r| format!("{:.1}", r.travel.length)),
    );
    row(
        "retractions",
        g(plan_gcode, &|r| r.retractions.to_string()),
        g(base_gcode, &|r| r.retractions.to_string()),
    );
    row(
        "print time (min, accel-free)",
        g(plan_gcode, &|r| format!("{:.1}", r.print_time / 60.0)),
        g(base_gcode, &|r| format!("{:.1}", r.print_time / 60.0)),
    );
}
