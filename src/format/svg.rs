//! SVG preview of a field and its deposition paths, like the paper's Fig. 8.
//!
//! The picture is the XY projection seen from above (+z towards the viewer),
//! with y pointing up:
//!
//! * each column `(ix, iy)` of the grid holding at least one solid element is
//!   a light grey square whose opacity is the column's solid material: the
//!   sum of its solid elements' densities divided by `nz` (for a one-layer
//!   field such as the MBB beam, simply the element's density; in 3-D,
//!   interior voids show as lighter squares);
//! * the orientation of the densest solid element in the column (ties: the
//!   lowest `iz`) is a short dark line through the square's centre, drawn as
//!   its XY projection, so a direction leaving the XY plane gives a shorter
//!   line (and one along z none at all);
//! * paths (world coordinates, like the grid's origin) are polylines of width
//!   [`PreviewOptions::road_width`] in model units, drawn with some
//!   transparency so overlaps show, lowest first, each coloured by its mean z
//!   on the viridis ramp over the range of all paths' mean z — or, with
//!   [`PathColour::Alignment`], each segment by its angle to the field
//!   (0°–90°, grey outside the solid), or, with [`PathColour::Order`],
//!   each path by its place in the list, drawn first to last;
//! * a title line gives the grid, the solid count and the path counts (plus
//!   [`PreviewOptions::title`]), and a legend below the drawing maps z (or
//!   the angle) to colour.
//!
//! Coordinates are in pixels with two decimals. Non-finite path points are
//! skipped, and nonsensical options fall back to their defaults, so any input
//! gives a valid SVG document.

use crate::field::OrientationField;
use crate::{DepositionPath, Real, Vec3};
use std::fmt::Write as _;

/// Options of [`svg`].
#[derive(Debug, Clone, PartialEq)]
pub struct PreviewOptions {
    /// Width of the picture in pixels (default 1600; values outside
    /// `[200, 20000]` are clamped, a non-finite one gives the default).
    pub width_px: Real,
    /// Stroke width of the paths in model units: the road width (default
    /// 0.7 mm, the paper's `d_sep`).
    pub road_width: Real,
    /// Opacity of the path strokes in `[0, 1]` (default 0.6).
    pub path_opacity: Real,
    /// Extra text for the title line, e.g. summary figures.
    pub title: Option<String>,
    /// Draw only the paths whose mean z lies within `±layer_height/2` of this
    /// value (default `None`: all paths). Colours stay those of the full z
    /// range, so pictures of different layers compare.
    pub layer: Option<Real>,
    /// Thickness of the layer selected by [`layer`](Self::layer) (default
    /// `0.7·√3/2 ≈ 0.606`, the layer spacing of the hexagon seed pattern at
    /// `d_sep = 0.7`).
    pub layer_height: Real,
    /// Draw the element orientations (default true).
    pub show_orientations: bool,
    /// What the path colour shows (default [`PathColour::Layer`]).
    pub colour: PathColour,
}

/// What the colour of a path shows in [`svg`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PathColour {
    /// The path's mean z on the viridis ramp over all paths' range.
    #[default]
    Layer,
    /// Per segment, the angle between the segment and the orientation of
    /// the solid element at its midpoint, folded into [0°, 90°] (as
    /// `metrics` measures alignment), on the viridis ramp from 0° to 90°
    /// in 1° steps; segments whose midpoint is not in a solid element are
    /// grey.
    Alignment,
    /// The path's place in the list, first to last on the viridis ramp,
    /// drawn in that order (later ones on top): the print order when the
    /// paths are given as printed.
    Order,
}

impl Default for PreviewOptions {
    fn default() -> Self {
        Self {
            width_px: 1600.0,
            road_width: 0.7,
            path_opacity: 0.6,
            title: None,
            layer: None,
            layer_height: 0.7 * 0.75_f64.sqrt(),
            show_orientations: true,
            colour: PathColour::Layer,
        }
    }
}

impl PreviewOptions {
    /// The options with every nonsensical value replaced by its default.
    fn sanitised(&self) -> Self {
        let d = Self::default();
        let positive = |v: Real, default: Real| {
            if v.is_finite() && v > 0.0 {
                v
            } else {
                default
            }
        };
        Self {
            width_px: if self.width_px.is_finite() {
                self.width_px.clamp(200.0, 20000.0)
            } else {
                d.width_px
            },
            road_width: positive(self.road_width, d.road_width),
            path_opacity: if self.path_opacity.is_finite() {
                self.path_opacity.clamp(0.0, 1.0)
            } else {
                d.path_opacity
            },
            title: self.title.clone(),
            layer: self.layer.filter(|z| z.is_finite()),
            layer_height: positive(self.layer_height, d.layer_height),
            show_orientations: self.show_orientations,
            colour: self.colour,
        }
    }
}

/// Outer margin, title band and legend band, in pixels.
const MARGIN: Real = 24.0;
const TITLE_BAND: Real = 36.0;
const LEGEND_BAND: Real = 60.0;
/// The drawing is at most this many times as tall as the picture is wide.
const MAX_ASPECT: Real = 4.0;
/// Mapped coordinates beyond this many pixels are dropped.
const MAX_PX: Real = 1e7;

/// Matplotlib's viridis at 0, 0.1, …, 1.
const VIRIDIS: [[u8; 3]; 11] = [
    [0x44, 0x01, 0x54],
    [0x48, 0x24, 0x75],
    [0x41, 0x44, 0x87],
    [0x35, 0x5f, 0x8d],
    [0x2a, 0x78, 0x8e],
    [0x21, 0x91, 0x8c],
    [0x22, 0xa8, 0x84],
    [0x44, 0xbf, 0x70],
    [0x7a, 0xd1, 0x51],
    [0xbd, 0xdf, 0x26],
    [0xfd, 0xe7, 0x25],
];

/// Colour of segments outside the solid (alignment view).
const GREY: &str = "9a9a9a";

/// Alignment bins (degrees) of the alignment view.
const ANGLE_STEP: Real = 1.0;

/// Draws `path` segment by segment, coloured by alignment, merging runs of
/// segments of the same colour into one polyline.
fn draw_aligned(out: &mut String, field: &OrientationField, view: &View, path: &[Vec3]) {
    let grid = field.grid();
    let pts: Vec<Vec3> = path.iter().copied().filter(|p| p.is_finite()).collect();
    let mut run: Option<(String, String)> = None; // (colour, points)
    let flush = |out: &mut String, run: &mut Option<(String, String)>| {
        if let Some((c, p)) = run.take() {
            let _ = writeln!(out, r#"<polyline stroke="{c}" points="{p}"/>"#);
        }
    };
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let u = b - a;
        let (Some((ax, ay)), Some((bx, by))) = (view.map(a.x, a.y), view.map(b.x, b.y)) else {
            flush(out, &mut run);
            continue;
        };
        let colour = match field.solid_element_at_local(grid.to_local((a + b) / 2.0)) {
            Some(i) if u.length() > 0.0 => {
                let o = field.orientations()[i];
                let angle = u.cross(o).length().atan2(u.dot(o).abs()).to_degrees();
                let bin = (angle / ANGLE_STEP).round() * ANGLE_STEP;
                viridis(bin / 90.0)
            }
            _ => format!("#{GREY}"),
        };
        match &mut run {
            Some((c, p)) if *c == colour => {
                let _ = write!(p, " {},{}", f2(bx), f2(by));
            }
            _ => {
                flush(out, &mut run);
                run = Some((
                    colour,
                    format!("{},{} {},{}", f2(ax), f2(ay), f2(bx), f2(by)),
                ));
            }
        }
    }
    flush(out, &mut run);
}

/// Viridis colour at `t` in `[0, 1]` (clamped), as `#rrggbb`.
fn viridis(t: Real) -> String {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (VIRIDIS.len() - 1) as Real;
    let i = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - i as Real;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    let c: [u8; 3] =
        std::array::from_fn(|k| (a[k] as Real + (b[k] as Real - a[k] as Real) * f).round() as u8);
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

/// `x` with two decimals, without a negative zero.
fn f2(x: Real) -> String {
    let s = format!("{x:.2}");
    if s == "-0.00" {
        "0.00".into()
    } else {
        s
    }
}

/// Escapes text for XML character data and attribute values.
fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            // Characters XML 1.0 does not allow at all.
            c if (c as u32) < 0x20 && !matches!(c, '\t' | '\n' | '\r') => out.push(' '),
            c => out.push(c),
        }
    }
    out
}

/// World XY to picture pixels.
struct View {
    xmin: Real,
    ymax: Real,
    scale: Real,
    top: Real,
}

impl View {
    fn map(&self, x: Real, y: Real) -> Option<(Real, Real)> {
        let px = MARGIN + (x - self.xmin) * self.scale;
        let py = self.top + (self.ymax - y) * self.scale;
        (px.is_finite() && py.is_finite() && px.abs() < MAX_PX && py.abs() < MAX_PX)
            .then_some((px, py))
    }
}

/// Mean z of a path's finite points.
fn mean_z(path: &[Vec3]) -> Option<Real> {
    let (sum, n) = path
        .iter()
        .filter(|p| p.is_finite())
        .fold((0.0, 0usize), |(s, n), p| (s + p.z, n + 1));
    let m = sum / n as Real;
    (n > 0 && m.is_finite()).then_some(m)
}

/// Renders the XY projection of `field` and `paths` (world coordinates) as an
/// SVG document; see the [module documentation](self).
pub fn svg(field: &OrientationField, paths: &[DepositionPath], opts: &PreviewOptions) -> String {
    let opts = opts.sanitised();
    let grid = field.grid();
    let [nx, ny, nz] = grid.dims();
    let e = grid.element_size();
    let (lo, hi) = (grid.origin(), grid.origin() + grid.extent());

    // Frame: the grid, grown to hold every finite path point unless that
    // would be absurdly large, plus a road width all round.
    let (mut bx0, mut by0, mut bx1, mut by1) = (lo.x, lo.y, hi.x, hi.y);
    for p in paths.iter().flatten().filter(|p| p.is_finite()) {
        bx0 = bx0.min(p.x);
        by0 = by0.min(p.y);
        bx1 = bx1.max(p.x);
        by1 = by1.max(p.y);
    }
    let size = (hi.x - lo.x).max(hi.y - lo.y);
    let sane = |span: Real| span.is_finite() && span <= 1e3 * size;
    if !(sane(bx1 - bx0) && sane(by1 - by0)) {
        (bx0, by0, bx1, by1) = (lo.x, lo.y, hi.x, hi.y);
    }
    let pad = opts.road_width;
    let (bx0, by0, bx1, by1) = (bx0 - pad, by0 - pad, bx1 + pad, by1 + pad);
    let (bw, bh) = (bx1 - bx0, by1 - by0);

    let width = opts.width_px;
    let plot_w = width - 2.0 * MARGIN;
    let drawable = bw.is_finite() && bh.is_finite() && bw > 0.0 && bh > 0.0;
    let scale = if drawable {
        (plot_w / bw).min(MAX_ASPECT * width / bh)
    } else {
        0.0
    };
    let drawable = drawable && scale.is_finite() && scale > 0.0;
    let plot_h = if drawable { bh * scale } else { 0.0 };

    // Paths to draw, with their mean z; the colour range is over all paths.
    let means: Vec<Option<Real>> = paths.iter().map(|p| mean_z(p)).collect();
    let (zmin, zmax) = means
        .iter()
        .flatten()
        .fold((Real::INFINITY, Real::NEG_INFINITY), |(a, b), &z| {
            (a.min(z), b.max(z))
        });
    let has_z = zmin <= zmax;
    let order = opts.colour == PathColour::Order;
    // Each drawn path with its key: mean z, or its index by order.
    let mut drawn: Vec<(Real, &[Vec3])> = paths
        .iter()
        .zip(&means)
        .enumerate()
        .filter_map(|(i, (p, m))| {
            let z = m.as_ref().copied()?;
            let key = if order { i as Real } else { z };
            Some((z, key, p.as_slice()))
        })
        .filter(|&(z, _, _)| {
            opts.layer
                .is_none_or(|l| (z - l).abs() <= opts.layer_height / 2.0)
        })
        .map(|(_, key, p)| (key, p))
        .collect();
    drawn.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (zmin, zmax) = if order {
        (0.0, paths.len().saturating_sub(1) as Real)
    } else {
        (zmin, zmax)
    };
    let colour_of = |z: Real| {
        if zmax > zmin {
            viridis((z - zmin) / (zmax - zmin))
        } else {
            viridis(0.5)
        }
    };

    let legend = has_z && drawable;
    let height = MARGIN + TITLE_BAND + plot_h + if legend { LEGEND_BAND } else { 0.0 } + MARGIN;
    let view = View {
        xmin: bx0,
        ymax: by1,
        scale,
        top: MARGIN + TITLE_BAND,
    };

    let mut out = String::with_capacity(64 * 1024);
    let _ = writeln!(out, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif">"#,
        w = f2(width),
        h = f2(height)
    );
    let _ = writeln!(out, r#"<rect width="100%" height="100%" fill="white"/>"#);

    // Title.
    let mut title = format!(
        "vdpg: {nx}\u{d7}{ny}\u{d7}{nz} elements of {e}, {} solid; {} of {} paths",
        field.solid_count(),
        drawn.len(),
        paths.len()
    );
    if let Some(l) = opts.layer {
        let _ = write!(
            title,
            "; layer z = {} \u{b1} {}",
            f2(l),
            f2(opts.layer_height / 2.0)
        );
    }
    if let Some(t) = &opts.title {
        let _ = write!(title, "; {t}");
    }
    let _ = writeln!(
        out,
        r##"<text x="{}" y="{}" font-size="18" fill="#222">{}</text>"##,
        f2(MARGIN),
        f2(MARGIN + 20.0),
        escape(&title)
    );
    if !drawable {
        let _ = writeln!(
            out,
            r##"<text x="{}" y="{}" font-size="14" fill="#a00">cannot draw: the extent is not finite</text>"##,
            f2(MARGIN),
            f2(MARGIN + TITLE_BAND + 14.0)
        );
        out.push_str("</svg>\n");
        return out;
    }

    // Elements: per column the densest solid element and the solid material.
    let mut columns: Vec<Option<usize>> = vec![None; nx * ny];
    let mut material: Vec<Real> = vec![0.0; nx * ny];
    for iz in 0..nz {
        for iy in 0..ny {
            for ix in 0..nx {
                let i = grid.element_index(ix, iy, iz);
                if !field.is_solid(i) {
                    continue;
                }
                let c = ix + nx * iy;
                material[c] += field.densities()[i];
                if columns[c].is_none_or(|j| field.densities()[i] > field.densities()[j]) {
                    columns[c] = Some(i);
                }
            }
        }
    }
    if let (Some((x0, y0)), Some((x1, y1))) = (view.map(lo.x, hi.y), view.map(hi.x, lo.y)) {
        let _ = writeln!(
            out,
            r##"<rect id="grid-outline" x="{}" y="{}" width="{}" height="{}" fill="none" stroke="#999" stroke-width="1"/>"##,
            f2(x0),
            f2(y0),
            f2(x1 - x0),
            f2(y1 - y0)
        );
    }
    let cell = f2(e * scale);
    out.push_str("<g id=\"elements\" fill=\"#b4b4b4\" stroke=\"none\">\n");
    for (c, slot) in columns.iter().enumerate() {
        if slot.is_none() {
            continue;
        }
        let (ix, iy) = (c % nx, c / nx);
        let x = lo.x + ix as Real * e;
        let y = lo.y + (iy + 1) as Real * e;
        if let Some((px, py)) = view.map(x, y) {
            let _ = writeln!(
                out,
                r#"<rect x="{}" y="{}" width="{cell}" height="{cell}" fill-opacity="{}"/>"#,
                f2(px),
                f2(py),
                f2(material[c] / nz as Real)
            );
        }
    }
    out.push_str("</g>\n");
    if opts.show_orientations {
        let _ = write!(
            out,
            r##"<path id="orientations" fill="none" stroke="#333" stroke-width="{}" stroke-linecap="round" d=""##,
            f2((0.06 * e * scale).max(0.8))
        );
        for (c, slot) in columns.iter().enumerate() {
            let Some(i) = *slot else { continue };
            let o = field.orientations()[i];
            let half = 0.35 * e * Vec3::new(o.x, o.y, 0.0);
            if half.length() < 0.02 * e {
                continue;
            }
            let centre = lo + Vec3::new((c % nx) as Real + 0.5, (c / nx) as Real + 0.5, 0.0) * e;
            let (a, b) = (centre - half, centre + half);
            if let (Some((ax, ay)), Some((bx, by))) = (view.map(a.x, a.y), view.map(b.x, b.y)) {
                let _ = write!(out, "M{} {}L{} {}", f2(ax), f2(ay), f2(bx), f2(by));
            }
        }
        out.push_str("\"/>\n");
    }

    // Paths, lowest first.
    let _ = writeln!(
        out,
        r#"<g id="paths" fill="none" stroke-width="{}" stroke-opacity="{}" stroke-linecap="round" stroke-linejoin="round">"#,
        f2(opts.road_width * scale),
        f2(opts.path_opacity)
    );
    for (z, path) in &drawn {
        if opts.colour == PathColour::Alignment {
            draw_aligned(&mut out, field, &view, path);
            continue;
        }
        let mut points = String::new();
        let mut last: Option<(String, String)> = None;
        let mut count = 0;
        for p in path.iter().filter(|p| p.is_finite()) {
            let Some((px, py)) = view.map(p.x, p.y) else {
                continue;
            };
            let here = (f2(px), f2(py));
            if last.as_ref() == Some(&here) {
                continue;
            }
            if count > 0 {
                points.push(' ');
            }
            let _ = write!(points, "{},{}", here.0, here.1);
            last = Some(here);
            count += 1;
        }
        if count == 0 {
            continue;
        }
        if count == 1 {
            // A dot: a zero-length polyline shows as its round caps.
            let single = points.clone();
            points.push(' ');
            points.push_str(&single);
        }
        let _ = writeln!(
            out,
            r#"<polyline stroke="{}" points="{points}"/>"#,
            colour_of(*z)
        );
    }
    out.push_str("</g>\n");

    // Legend: z → colour.
    if legend {
        let y = MARGIN + TITLE_BAND + plot_h + 18.0;
        let bar_w = plot_w.min(480.0);
        out.push_str("<g id=\"legend\" font-size=\"14\" fill=\"#222\">\n");
        out.push_str("<defs><linearGradient id=\"viridis\" x1=\"0\" x2=\"1\" y1=\"0\" y2=\"0\">");
        for k in 0..VIRIDIS.len() {
            let t = k as Real / (VIRIDIS.len() - 1) as Real;
            let _ = write!(
                out,
                r#"<stop offset="{}" stop-color="{}"/>"#,
                f2(t),
                viridis(t)
            );
        }
        out.push_str("</linearGradient></defs>\n");
        let label_x = MARGIN;
        let bar_x = MARGIN + 70.0;
        let aligned = opts.colour == PathColour::Alignment;
        let (zmin, zmax) = if aligned { (0.0, 90.0) } else { (zmin, zmax) };
        let _ = writeln!(
            out,
            r#"<text x="{}" y="{}">{}</text>"#,
            f2(label_x),
            f2(y + 14.0),
            if aligned {
                "angle \u{b0}"
            } else if order {
                "order"
            } else {
                "path z"
            }
        );
        if aligned {
            let _ = writeln!(
                out,
                r##"<rect x="{}" y="{}" width="36" height="18" fill="#{GREY}"/><text x="{}" y="{}">outside the solid</text>"##,
                f2(bar_x + bar_w + 24.0),
                f2(y),
                f2(bar_x + bar_w + 66.0),
                f2(y + 14.0)
            );
        }
        if zmax > zmin {
            let _ = writeln!(
                out,
                r#"<rect x="{}" y="{}" width="{}" height="18" fill="url(#viridis)"/>"#,
                f2(bar_x),
                f2(y),
                f2(bar_w)
            );
            for (t, anchor) in [(0.0, "start"), (0.5, "middle"), (1.0, "end")] {
                let _ = writeln!(
                    out,
                    r#"<text x="{}" y="{}" text-anchor="{anchor}">{}</text>"#,
                    f2(bar_x + t * bar_w),
                    f2(y + 36.0),
                    if order {
                        // 1-based: the first path printed is path 1.
                        format!("{}", (zmin + t * (zmax - zmin)).round() as usize + 1)
                    } else {
                        f2(zmin + t * (zmax - zmin))
                    }
                );
            }
        } else {
            let _ = writeln!(
                out,
                r#"<rect x="{}" y="{}" width="36" height="18" fill="{}"/>"#,
                f2(bar_x),
                f2(y),
                viridis(0.5)
            );
            let _ = writeln!(
                out,
                r#"<text x="{}" y="{}">z = {}</text>"#,
                f2(bar_x + 44.0),
                f2(y + 14.0),
                f2(zmin)
            );
        }
        out.push_str("</g>\n");
    }
    out.push_str("</svg>\n");
    out
}

/// A picture of an as-printed evaluation
/// ([`crate::quality::mechanics::Evaluation`]): per layer, lowest at the
/// bottom, every finite element coloured by its Tsai–Hill index at the
/// unit load against the peak (white: no road; blue → red: 0 → the peak),
/// a short stroke along its main road direction on every fourth element,
/// and a ring where the index peaks outside the exclusion zones.
pub fn failure_map(r: &crate::quality::mechanics::Evaluation) -> String {
    let [cx, cy] = r.cells;
    let px = (900.0 / cx as Real).clamp(1.0, 12.0);
    let (w, h_layer) = (cx as Real * px, cy as Real * px);
    let gap = 18.0;
    let layers = r.index.len();
    let height = layers as Real * (h_layer + gap) + gap;
    let peak = r
        .failure_at
        .map_or(r.peak_index_everywhere, |p| p.index)
        .max(Real::MIN_POSITIVE);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{:.0}" height="{height:.0}" viewBox="0 0 {:.0} {height:.0}" font-family="sans-serif" font-size="11">"#,
        w + 20.0,
        w + 20.0
    );
    for k in 0..layers {
        // Layer 0 at the bottom of the picture.
        let top = gap + (layers - 1 - k) as Real * (h_layer + gap);
        let _ = writeln!(
            s,
            r#"<text x="10" y="{:.1}">layer {k} (z {:.3} mm): Tsai-Hill index / peak {peak:.4}</text>"#,
            top - 4.0,
            r.layer_z.get(k).copied().unwrap_or(0.0)
        );
        for iy in 0..cy {
            for ix in 0..cx {
                let c = ix + cx * iy;
                let (x, y) = (10.0 + ix as Real * px, top + (cy - 1 - iy) as Real * px);
                let fill = if r.angle[k][c].is_nan() {
                    "#ffffff".to_owned()
                } else {
                    let t = (Real::from(r.index[k][c]) / peak).clamp(0.0, 1.0);
                    let (rr, bb) = ((255.0 * t) as u8, (255.0 * (1.0 - t)) as u8);
                    format!("#{rr:02x}40{bb:02x}")
                };
                let _ = writeln!(
                    s,
                    r#"<rect x="{x:.2}" y="{y:.2}" width="{px:.2}" height="{px:.2}" fill="{fill}"/>"#
                );
                let a = Real::from(r.angle[k][c]);
                if ix % 4 == 2 && iy % 4 == 2 && a.is_finite() {
                    let (dx, dy) = (a.cos() * px * 1.6, -a.sin() * px * 1.6);
                    let (mx, my) = (x + px / 2.0, y + px / 2.0);
                    let _ = writeln!(
                        s,
                        r##"<line x1="{:.2}" y1="{:.2}" x2="{:.2}" y2="{:.2}" stroke="#000" stroke-width="0.6"/>"##,
                        mx - dx,
                        my - dy,
                        mx + dx,
                        my + dy
                    );
                }
            }
        }
        if let Some(p) = r.failure_at.filter(|p| p.layer == k) {
            let _ = writeln!(
                s,
                r##"<circle cx="{:.2}" cy="{:.2}" r="{:.1}" fill="none" stroke="#00c000" stroke-width="2"/>"##,
                10.0 + (p.position[0] - r.origin[0]) / r.cell * px,
                top + h_layer - (p.position[1] - r.origin[1]) / r.cell * px,
                (3.0 * px).max(6.0)
            );
        }
    }
    s.push_str("</svg>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cases;
    use quick_xml::events::Event;
    use quick_xml::Reader;
    use std::collections::HashMap;

    /// Parses the document with a real XML parser (balanced and matching
    /// tags, well-formed attributes) and returns, per element name, how many
    /// there are, and the text content.
    fn parse(svg: &str) -> (HashMap<String, usize>, String) {
        let mut reader = Reader::from_str(svg);
        let mut counts = HashMap::new();
        let mut text = String::new();
        let mut depth = 0usize;
        let mut roots = 0;
        loop {
            let event = reader.read_event().expect("well-formed XML");
            let start = match &event {
                Event::Start(s) | Event::Empty(s) => Some(s.clone()),
                _ => None,
            };
            if let Some(s) = start {
                let name = String::from_utf8(s.name().as_ref().to_vec()).unwrap();
                if depth == 0 {
                    roots += 1;
                    assert_eq!(name, "svg");
                }
                for a in s.attributes() {
                    let a = a.expect("well-formed attribute");
                    let v = a
                        .normalized_value(quick_xml::XmlVersion::Implicit1_0)
                        .expect("valid escapes");
                    for bad in ["NaN", "inf"] {
                        assert!(!v.contains(bad), "{name}: {v}");
                    }
                }
                *counts.entry(name).or_insert(0) += 1;
            }
            match event {
                Event::Start(_) => depth += 1,
                Event::End(_) => depth -= 1,
                Event::Text(t) => text.push_str(&t.decode().unwrap()),
                Event::GeneralRef(r) => {
                    let name = r.decode().unwrap();
                    text.push_str(match name.as_ref() {
                        "amp" => "&",
                        "lt" => "<",
                        "gt" => ">",
                        "quot" => "\"",
                        "apos" => "'",
                        other => panic!("unknown entity {other}"),
                    });
                }
                Event::Eof => break,
                _ => {}
            }
        }
        assert_eq!((depth, roots), (0, 1));
        (counts, text)
    }

    fn polylines(svg: &str) -> Vec<&str> {
        svg.lines().filter(|l| l.starts_with("<polyline")).collect()
    }

    #[test]
    fn mbb_without_paths_is_valid_and_small() {
        let f = cases::mbb(0.5).unwrap();
        let s = svg(&f, &[], &PreviewOptions::default());
        let (counts, text) = parse(&s);
        // Background, outline and one square per solid element.
        let solid = f.solid_count();
        assert_eq!(solid, 218, "the optimiser's MBB at threshold 0.5");
        assert_eq!(counts["rect"], 2 + solid);
        assert_eq!(counts.get("polyline"), None);
        assert!(text.contains("60\u{d7}8\u{d7}1 elements") && text.contains("218 solid"));
        assert!(s.contains(r#"width="1600.00""#));
        assert!(s.len() < 60_000, "{} bytes", s.len());
        // Every number has at most two decimals.
        for chunk in s.split('.').skip(1) {
            let digits = chunk.chars().take_while(char::is_ascii_digit).count();
            assert!(digits <= 2, "...{}", &chunk[..chunk.len().min(10)]);
        }
    }

    #[test]
    fn order_colours_paths_first_to_last_whatever_their_z() {
        let f = cases::block(10, 5, 1, 1.0, Vec3::X).unwrap();
        // Given top first: by order the top one is first (dark) and is
        // drawn first; by layer it would be last (yellow).
        let paths = vec![
            vec![Vec3::new(2.0, 3.0, 1.5), Vec3::new(9.0, 3.0, 1.5)],
            vec![Vec3::new(2.0, 1.0, 0.9), Vec3::new(9.0, 1.0, 0.9)],
            vec![Vec3::new(1.0, 1.0, 0.3), Vec3::new(1.0, 4.0, 0.3)],
        ];
        let opts = PreviewOptions {
            colour: PathColour::Order,
            ..PreviewOptions::default()
        };
        let s = svg(&f, &paths, &opts);
        let lines = polylines(&s);
        assert_eq!(lines.len(), 3);
        assert!(lines[0].contains(&viridis(0.0)), "{}", lines[0]);
        assert!(lines[1].contains(&viridis(0.5)));
        assert!(lines[2].contains(&viridis(1.0)));
        let (_, text) = parse(&s);
        assert!(text.contains("order"), "{text}");
        // The legend's ends are the first and the last path, 1-based.
        assert!(s.contains(">1</text>") && s.contains(">3</text>"), "{s}");
        // By layer the same path is drawn last, in the ramp's other end.
        let layered = svg(&f, &paths, &PreviewOptions::default());
        let by_layer = polylines(&layered);
        let points = |l: &str| l.split("points=").nth(1).unwrap().to_owned();
        assert_eq!(points(lines[0]), points(by_layer[2]));
        assert!(by_layer[2].contains(&viridis(1.0)));
    }

    #[test]
    fn paths_are_coloured_by_z_and_y_is_flipped() {
        let f = cases::block(10, 5, 1, 1.0, Vec3::X).unwrap();
        let paths = vec![
            vec![Vec3::new(1.0, 1.0, 0.3), Vec3::new(1.0, 4.0, 0.3)],
            vec![Vec3::new(2.0, 1.0, 0.9), Vec3::new(9.0, 1.0, 0.9)],
            vec![Vec3::new(2.0, 3.0, 1.5), Vec3::new(9.0, 3.0, 1.5)],
        ];
        let opts = PreviewOptions {
            title: Some("coverage <77%> & \"more\"".into()),
            ..PreviewOptions::default()
        };
        let s = svg(&f, &paths, &opts);
        let (counts, text) = parse(&s);
        assert_eq!(counts["polyline"], 3);
        assert!(text.contains("coverage <77%> & \"more\""), "{text}");
        assert!(text.contains("3 of 3 paths"));
        let lines = polylines(&s);
        // Drawn lowest first, from the start to the end of the ramp.
        assert!(lines[0].contains("#440154"), "{}", lines[0]);
        assert!(lines[1].contains(&viridis(0.5)));
        assert!(lines[2].contains("#fde725"));
        // y up: the first path climbs, so its SVG y decreases.
        let pts: Vec<(Real, Real)> = lines[0]
            .split("points=\"")
            .nth(1)
            .unwrap()
            .trim_end_matches("\"/>")
            .split(' ')
            .map(|p| {
                let (x, y) = p.split_once(',').unwrap();
                (x.parse().unwrap(), y.parse().unwrap())
            })
            .collect();
        assert_eq!(pts.len(), 2);
        assert!(pts[0].1 > pts[1].1 && pts[0].0 == pts[1].0, "{pts:?}");
        // Road width in model units: 0.7 mm at the picture's scale.
        let scale = (1600.0 - 2.0 * MARGIN) / (10.0 + 2.0 * 0.7);
        assert!(s.contains(&format!(r#"stroke-width="{}""#, f2(0.7 * scale))));
        assert_eq!(counts["stop"], 11);
    }

    #[test]
    fn alignment_colours_each_segment_by_its_angle_to_the_field() {
        // Field along +X on a 10 × 5 block: a path along X, then turning
        // to 45°, then to Y, then leaving the part.
        let f = cases::block(10, 5, 1, 1.0, Vec3::X).unwrap();
        let path = vec![
            Vec3::new(1.0, 1.0, 0.5),
            Vec3::new(3.0, 1.0, 0.5),
            Vec3::new(4.0, 2.0, 0.5),
            Vec3::new(4.0, 4.0, 0.5),
            Vec3::new(4.0, 7.0, 0.5),
        ];
        let opts = PreviewOptions {
            colour: PathColour::Alignment,
            ..Default::default()
        };
        let picture = svg(&f, std::slice::from_ref(&path), &opts);
        let (_, text) = parse(&picture);
        assert!(
            text.contains("angle") && text.contains("outside the solid"),
            "{text}"
        );
        let strokes: Vec<&str> = polylines(&picture)
            .iter()
            .map(|l| l.split('"').nth(1).unwrap())
            .collect();
        // 0°, 45°, 90° inside; the last segment's midpoint (4, 5.5) is
        // outside the grid.
        assert_eq!(
            strokes,
            [viridis(0.0), viridis(0.5), viridis(1.0), format!("#{GREY}")]
        );
        // Flipping the field's signs changes no path colour.
        assert_eq!(
            polylines(&svg(&f.flipped(), &[path], &opts)),
            polylines(&picture)
        );
    }

    #[test]
    fn layer_option_selects_paths_by_mean_z() {
        let f = cases::block(10, 5, 2, 1.0, Vec3::X).unwrap();
        let path = |z: Real| vec![Vec3::new(1.0, 1.0, z), Vec3::new(5.0, 2.0, z)];
        let paths = vec![path(0.3), path(0.9), path(1.5), path(0.95)];
        let opts = PreviewOptions {
            layer: Some(0.9),
            layer_height: 0.6,
            ..PreviewOptions::default()
        };
        let s = svg(&f, &paths, &opts);
        let (counts, text) = parse(&s);
        assert_eq!(counts["polyline"], 2);
        assert!(text.contains("2 of 4 paths") && text.contains("layer z = 0.90"));
        // Colours stay those of the full z range.
        assert!(polylines(&s).iter().all(|l| !l.contains("#440154")));
    }

    #[test]
    fn three_d_fields_project_by_column() {
        let f = cases::bench3d(12, 6, 4, 1.0).unwrap();
        let s = svg(&f, &[], &PreviewOptions::default());
        let (counts, _) = parse(&s);
        let g = f.grid();
        let columns = (0..6)
            .flat_map(|iy| (0..12).map(move |ix| (ix, iy)))
            .filter(|&(ix, iy)| (0..4).any(|iz| f.is_solid(g.element_index(ix, iy, iz))))
            .count();
        assert!(columns < 72);
        assert_eq!(counts["rect"], 2 + columns);
        // A column through a spherical void holds less material.
        let opacities: Vec<Real> = s
            .lines()
            .filter_map(|l| l.split("fill-opacity=\"").nth(1))
            .map(|v| v.trim_end_matches("\"/>").parse().unwrap())
            .collect();
        let (lo, hi) = opacities
            .iter()
            .fold((1.0, 0.0), |(a, b): (Real, Real), &o| (a.min(o), b.max(o)));
        assert!(lo < 0.6 && hi > 0.75, "{lo} {hi}");
    }

    #[test]
    fn garbage_input_still_gives_valid_svg() {
        let f = cases::block(4, 4, 1, 1.0, Vec3::Z).unwrap();
        let paths = vec![
            vec![Vec3::new(Real::NAN, 0.0, 0.0), Vec3::new(1.0, 1.0, 0.5)],
            vec![Vec3::splat(Real::INFINITY)],
            vec![],
            vec![Vec3::new(1e300, -1e300, 0.0), Vec3::new(2.0, 2.0, 0.5)],
        ];
        let opts = PreviewOptions {
            width_px: Real::NAN,
            road_width: -1.0,
            path_opacity: 7.0,
            title: Some("\u{1}<".into()),
            layer: Some(Real::INFINITY),
            layer_height: 0.0,
            show_orientations: true,
            colour: PathColour::Layer,
        };
        let s = svg(&f, &paths, &opts);
        let aligned = PreviewOptions {
            colour: PathColour::Alignment,
            ..opts.clone()
        };
        parse(&svg(&f, &paths, &aligned));
        let (counts, _) = parse(&s);
        // A one-point path is a dot; the absurd point is left out.
        assert_eq!(counts["polyline"], 2);
        assert!(!s.contains("NaN") && !s.contains("inf"));
        // Orientations along z project to nothing.
        assert!(s.contains(r#"d=""/>"#));
        // An empty field view (no paths, options default) works too.
        parse(&svg(&f, &[], &PreviewOptions::default()));
    }

    #[test]
    #[should_panic(expected = "well-formed XML")]
    fn the_checker_rejects_unbalanced_tags() {
        parse("<svg><g></svg>");
    }

    #[test]
    fn viridis_ends_and_middle() {
        assert_eq!(viridis(0.0), "#440154");
        assert_eq!(viridis(1.0), "#fde725");
        assert_eq!(viridis(0.5), "#21918c");
        assert_eq!(viridis(-3.0), "#440154");
        assert_eq!(viridis(Real::NAN), "#440154");
        assert_eq!(f2(-0.001), "0.00");
        assert_eq!(escape("a<b&'c'\u{7}"), "a&lt;b&amp;&apos;c&apos; ");
    }
}
