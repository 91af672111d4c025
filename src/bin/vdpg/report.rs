//! The human-readable reports commands print: plan metrics and the G-code
//! figures (the same figures go to JSON through their `Serialize`).

use vdpg::gcode::emit::EmitReport;
use vdpg::metrics::{self, PlanMetrics};
use vdpg::solid::SolidModel;

pub(crate) fn print_gcode_report(r: &EmitReport, printer: &str) {
    println!(
        "  G-code ({printer}): {} layers, {} paths; travel {:.1} mm in {} moves \
         (input order {:.1} mm, greedy {:.1} mm), {} retractions",
        r.layers,
        r.paths,
        r.travel.length,
        r.travel.count,
        r.input_travel.length,
        r.greedy_travel.length,
        r.retractions
    );
    let t = r.print_time;
    println!(
        "  print time {}h{:02}m (acceleration-free estimate, a lower bound)  filament {:.2} m, {:.1} g",
        (t / 3600.0).floor(),
        ((t % 3600.0) / 60.0).round(),
        r.filament_length / 1000.0,
        r.filament_mass
    );
    let m = &r.merged;
    println!(
        "  segment floor {:.3} mm ({:.3} first layer): {} points merged in {} paths \
         (max deviation {:.4} mm), {} short segments kept in place, {} paths shorter than the floor",
        m.min_segment,
        m.min_segment_first_layer,
        m.points_removed,
        m.paths_changed,
        m.max_deviation,
        m.short_segments_kept,
        m.short_paths
    );
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".to_owned(), |v| format!("{v:.4}"))
}

pub(crate) fn print_metrics(m: &PlanMetrics, before: Option<&metrics::Spacing>, secs: f64) {
    println!(
        "  paths: {}  total length {:.1} mm  (mean {:.2}, min {:.2}, max {:.2})",
        m.path_count, m.total_length, m.mean_path_length, m.min_path_length, m.max_path_length
    );
    if let Some(b) = before {
        println!(
            "  min spacing before linearisation: {}  (1st percentile {})",
            fmt_opt(b.summary.min),
            fmt_opt(b.summary.p1)
        );
    }
    println!(
        "  min spacing after linearisation:  {}  (1st percentile {})",
        fmt_opt(m.spacing.min),
        fmt_opt(m.spacing.p1)
    );
    println!(
        "  coverage {:.2} % (±{:.2} bound, ±{:.4} s.e.)  overlap {:.2} %  over-deposition {:+.2} %  outside solid {:.1} mm³",
        m.ratios.coverage * 100.0,
        m.coverage_error_bound * 100.0,
        m.coverage_std_error * 100.0,
        m.ratios.overlap * 100.0,
        m.ratios.over_deposition * 100.0,
        m.outside_solid_volume
    );
    println!(
        "  volumes: solid {:.0}  union in solid {:.0}  tubes {:.0} mm³  (against the {} solid)",
        m.solid_volume,
        m.union_volume_in_solid,
        m.tube_volume,
        m.solid.name()
    );
    let (other, name) = match m.solid {
        SolidModel::Voxel => (&m.smooth, SolidModel::Smooth.name()),
        SolidModel::Smooth => (&m.voxel, SolidModel::Voxel.name()),
    };
    println!(
        "  against the {name} solid: coverage {:.2} %  over-deposition {:+.2} %  outside {:.1} mm³  (solid {:.0} mm³)",
        other.coverage * 100.0,
        other.over_deposition * 100.0,
        other.outside_solid_volume,
        other.solid_volume
    );
    println!(
        "  alignment error {}°, {} of the road within {}° of the field  (metrics took {:.2} s)",
        fmt_opt(m.alignment_error_deg),
        m.alignment_within_10deg
            .map_or_else(|| "n/a".to_owned(), |v| format!("{:.1} %", v * 100.0)),
        metrics::ALIGNED_WITHIN_DEG,
        secs
    );
}
