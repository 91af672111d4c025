//! `vdpg plan --png`: the SVG preview rendered to PNG with resvg.

use anyhow::{anyhow, Context, Result};

/// Renders an SVG document (as `vdpg::preview::svg` writes it) to PNG
/// bytes at its own pixel size. Text uses the system's fonts (DejaVu Sans
/// if installed); without any, the picture is drawn and the text left out.
pub(crate) fn render(svg: &str) -> Result<Vec<u8>> {
    let mut options = resvg::usvg::Options::default();
    let db = options.fontdb_mut();
    db.load_system_fonts();
    // The preview asks for `sans-serif`, which fontdb maps to Arial; use
    // DejaVu Sans (Debian's default) or else any installed family.
    let family = db
        .faces()
        .flat_map(|f| f.families.iter().map(|(name, _)| name.clone()))
        .find(|n| n == "DejaVu Sans")
        .or_else(|| {
            db.faces()
                .find_map(|f| f.families.first().map(|(n, _)| n.clone()))
        });
    if let Some(family) = family {
        db.set_sans_serif_family(family);
    }
    let tree = resvg::usvg::Tree::from_str(svg, &options).context("parsing the SVG preview")?;
    let size = tree.size().to_int_size();
    let mut pixmap =
        resvg::tiny_skia::Pixmap::new(size.width(), size.height()).ok_or_else(|| {
            anyhow!(
                "the preview has no area ({}×{} px)",
                size.width(),
                size.height()
            )
        })?;
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::default(),
        &mut pixmap.as_mut(),
    );
    pixmap.encode_png().context("encoding the PNG")
}
