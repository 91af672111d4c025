//! Golden figures of the built-in MBB cases — the optimiser's beam (`mbb`,
//! the default case), the beam-theory one (`mbb-beam`), the optimiser's
//! design four elements thick (`mbb-thick`) and as a 1 mm plate
//! (`mbb-plate`) — with the
//! paper's Table 1 parameters and the shipped defaults (docs/results.md). A change in the
//! planner that moves these is a change in behaviour: update the figures
//! (and docs/results.md) deliberately, in the same commit, saying why.

use vdpg::field::OrientationField;
use vdpg::metrics::{self, MetricsConfig};
use vdpg::solid::SolidModel;
use vdpg::{cases, plan, PlanParams};

/// What a golden test pins: the layer lattice (count, height), the pieces
/// placed (contour roads and streamlines) and the roads linking makes of them (their count, and the
/// connectors' total length), integration steps, total length, coverage,
/// overlap, over-deposition and alignment error (degrees). Starts per metre
/// are roads per metre of road.
struct Golden {
    layers: (usize, f64),
    pieces: usize,
    paths: usize,
    /// Contour roads among the pieces, and their total length (mm).
    contours: (usize, f64),
    connectors: f64,
    steps: usize,
    length: f64,
    coverage: f64,
    overlap: f64,
    over_deposition: f64,
    alignment_deg: f64,
}

fn check(field: &OrientationField, want: Golden) {
    check_with(field, &PlanParams::default(), want);
}

/// [`check`] with `params`; the metrics are against `params`' solid.
fn check_with(field: &OrientationField, params: &PlanParams, want: Golden) -> metrics::PlanMetrics {
    let field = &field.clone().with_solid_model(params.solid_model());
    let params = params.clone();
    let result = plan::plan(field, &params);
    let m = metrics::compute(field, &result.paths, &MetricsConfig::default()).unwrap();
    let raw = metrics::spacing(&result.streamlines, 0.7).unwrap();

    // One layer lattice: every road on one of its levels.
    let lattice = result.layout.lattice().expect("a layered plan");
    assert_eq!((lattice.count, lattice.height), want.layers, "layers");
    let z0 = field.grid().origin().z;
    for p in result.paths.iter().chain(&result.streamlines) {
        for q in p {
            let k = lattice.index(q.z - z0);
            assert_eq!(q.z, lattice.level(k) + z0, "{q} is off the lattice");
        }
    }

    // The guarantee, exactly.
    assert!(
        raw.summary.min.unwrap() >= 0.4 - 1e-9,
        "raw spacing {:?}",
        raw.summary.min
    );
    assert!(
        m.spacing.min.unwrap() >= 0.4 - 1e-9,
        "linearised spacing {:?}",
        m.spacing.min
    );

    // The golden figures (deterministic planner; the estimator's own error
    // is far below these tolerances, see docs/metrics.md).
    assert_eq!(result.pieces.len(), want.pieces, "pieces");
    assert_eq!(result.contour_pieces, want.contours.0, "contour roads");
    let contour_length: f64 = result.pieces[..result.contour_pieces]
        .iter()
        .flat_map(|p| p.windows(2))
        .map(|w| (w[1] - w[0]).length())
        .sum();
    assert_eq!(m.path_count, want.paths, "road count");
    assert_eq!(result.link.joins, want.pieces - want.paths, "joins");
    assert_eq!(
        result.stats.integration_steps, want.steps,
        "integration steps"
    );
    let close = |name: &str, got: f64, want: f64, tol: f64| {
        assert!(
            (got - want).abs() <= tol,
            "{name}: {got} vs golden {want} (±{tol})"
        );
    };
    close("total length", m.total_length, want.length, 0.5);
    close("contour length", contour_length, want.contours.1, 0.5);
    close(
        "connector length",
        result.link.connector_length,
        want.connectors,
        0.5,
    );
    close(
        "starts per metre",
        m.path_count as f64 / m.total_length * 1000.0,
        want.paths as f64 / want.length * 1000.0,
        0.01,
    );
    close("coverage", m.ratios.coverage, want.coverage, 0.0005);
    close("overlap", m.ratios.overlap, want.overlap, 0.0005);
    close(
        "over-deposition",
        m.ratios.over_deposition,
        want.over_deposition,
        0.0005,
    );
    close(
        "alignment error",
        m.alignment_error_deg.unwrap(),
        want.alignment_deg,
        0.01,
    );
    m
}

/// The default case: the MBB beam designed by `vdpg optimize --case mbb`.
#[test]
fn mbb_table_1_figures() {
    check(
        &cases::mbb(0.5).unwrap(),
        Golden {
            layers: (7, 0.571),
            pieces: 2820,
            paths: 1134,
            contours: (154, 5148.2),
            connectors: 1256.0,
            steps: 37915,
            length: 36823.9,
            coverage: 0.8722,
            overlap: 0.1187,
            over_deposition: 0.0157,
            alignment_deg: 7.04,
        },
    );
}

/// The beam-theory MBB beam (the default case of the planner-core issue).
#[test]
fn mbb_beam_table_1_figures() {
    check(
        &cases::mbb_beam(0.5).unwrap(),
        Golden {
            layers: (7, 0.571),
            pieces: 1725,
            paths: 927,
            contours: (182, 4932.1),
            connectors: 486.6,
            steps: 30865,
            length: 32673.3,
            coverage: 0.8540,
            overlap: 0.0788,
            over_deposition: -0.0554,
            alignment_deg: 3.16,
        },
    );
}

/// The optimiser's MBB design on 1 mm elements, four through its 4 mm
/// thickness: the same seven layers as `mbb` (the lattice follows the
/// part, not the mesh).
#[test]
fn mbb_thick_table_1_figures() {
    check(
        &cases::mbb_thick(0.5).unwrap(),
        Golden {
            layers: (7, 0.571),
            pieces: 3154,
            paths: 1239,
            contours: (140, 5049.7),
            connectors: 1446.9,
            steps: 40671,
            length: 37749.1,
            coverage: 0.8893,
            overlap: 0.1220,
            over_deposition: 0.0413,
            alignment_deg: 4.12,
        },
    );
}

/// The optimiser's MBB outline as a 1 mm plate: two layers of 0.5 mm, as
/// a slicer lays them.
#[test]
fn mbb_plate_table_1_figures() {
    check(
        &cases::mbb_plate(0.5).unwrap(),
        Golden {
            layers: (2, 0.5),
            pieces: 880,
            paths: 352,
            contours: (40, 1442.8),
            connectors: 401.0,
            steps: 11205,
            length: 10670.4,
            coverage: 0.9010,
            overlap: 0.1368,
            over_deposition: 0.1773,
            alignment_deg: 4.15,
        },
    );
}

/// The default case planned inside the smooth solid (`plan.solid =
/// "smooth"`, docs/continuity.md): the figures against it, and against the
/// voxel solid beside them.
#[test]
fn mbb_smooth_solid_figures() {
    let params = PlanParams::new(vdpg::PlanConfig {
        solid: SolidModel::Smooth,
        ..vdpg::PlanConfig::default()
    })
    .unwrap();
    let m = check_with(
        &cases::mbb(0.5).unwrap(),
        &params,
        Golden {
            layers: (7, 0.571),
            pieces: 2151,
            paths: 1068,
            contours: (392, 4691.9),
            connectors: 589.4,
            steps: 30644,
            length: 29681.7,
            coverage: 0.8599,
            overlap: 0.1358,
            over_deposition: 0.0143,
            alignment_deg: 6.93,
        },
    );
    assert_eq!(m.solid, SolidModel::Smooth);
    assert_eq!(m.smooth.coverage, m.ratios.coverage);
    // The smooth solid of the graded MBB design is 19 % smaller than its
    // voxels, and the plan covers 66 % of those.
    assert!(
        (m.smooth.solid_volume - 11262.0).abs() < 0.5,
        "{:?}",
        m.smooth
    );
    assert_eq!(m.voxel.solid_volume, 13952.0);
    assert!((m.voxel.coverage - 0.6583).abs() < 0.0005, "{:?}", m.voxel);
}
