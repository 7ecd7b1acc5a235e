//! The few SVG pieces every plot of the command line shares.

use std::fmt::Write as _;

/// Opens a `w` x `h` px drawing on white with `title` centred at `title_x`.
pub fn open(w: f64, h: f64, title_x: f64, title: &str) -> String {
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"{title_x}\" y=\"22\" text-anchor=\"middle\" font-size=\"14\">{title}</text>\n"
    )
}

/// The x-axis label centred at (`x`, `y`).
pub fn xlabel(s: &mut String, x: f64, y: f64, text: &str) {
    let _ = writeln!(
        s,
        "<text x=\"{x}\" y=\"{y}\" text-anchor=\"middle\">{text}</text>"
    );
}

/// The y-axis label, rotated, centred on a drawing `h` px high.
pub fn ylabel(s: &mut String, h: f64, text: &str) {
    let y = h / 2.0;
    let _ = writeln!(
        s,
        "<text x=\"16\" y=\"{y}\" transform=\"rotate(-90 16 {y})\" text-anchor=\"middle\">{text}</text>"
    );
}

/// Closes the drawing.
pub fn close(s: &mut String) {
    s.push_str("</svg>\n");
}

/// Writes the drawing `svg` to `path`: as it is for `.svg`, rasterised (resvg, at twice the
/// drawing's size) for `.png`. Text in a PNG needs a system font (any sans-serif; Debian's
/// fonts-dejavu-core); without one the PNG is written without its text and the returned
/// warning says so. Any other extension is an error naming the path.
pub fn write(path: &std::path::Path, svg: &str) -> anyhow::Result<Option<String>> {
    use anyhow::Context;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("svg") => {
            super::files::write_whole(path, svg.as_bytes())?;
            Ok(None)
        }
        Some("png") => {
            let mut opt = resvg::usvg::Options::default();
            let db = opt.fontdb_mut();
            db.load_system_fonts();
            // The drawing asks for `sans-serif`, which fontdb maps to Arial by default:
            // use a sans face this machine has (DejaVu on Debian), else any face.
            let family = ["DejaVu Sans", "Liberation Sans", "Noto Sans", "FreeSans"]
                .into_iter()
                .map(str::to_owned)
                .find(|f| {
                    db.faces()
                        .any(|face| face.families.iter().any(|(n, _)| n == f))
                })
                .or_else(|| {
                    db.faces()
                        .next()
                        .and_then(|f| f.families.first())
                        .map(|(n, _)| n.clone())
                });
            if let Some(f) = family {
                db.set_sans_serif_family(f);
            }
            let warning = (opt.fontdb.is_empty()).then(|| {
                format!(
                    "{}: no system font found, the plot has no text (install fonts-dejavu-core, or write .svg)",
                    path.display()
                )
            });
            let tree = resvg::usvg::Tree::from_str(svg, &opt)
                .map_err(|e| anyhow::anyhow!("{}: cannot draw the plot: {e}", path.display()))?;
            let scale = 2.0;
            let size = tree.size().to_int_size();
            let mut pixmap = resvg::tiny_skia::Pixmap::new(
                (size.width() as f32 * scale) as u32,
                (size.height() as f32 * scale) as u32,
            )
            .with_context(|| format!("{}: plot size {size:?} is empty", path.display()))?;
            resvg::render(
                &tree,
                resvg::tiny_skia::Transform::from_scale(scale, scale),
                &mut pixmap.as_mut(),
            );
            let png = pixmap
                .encode_png()
                .map_err(|e| anyhow::anyhow!("{}: cannot encode PNG: {e}", path.display()))?;
            super::files::write_whole(path, &png)?;
            Ok(warning)
        }
        _ => anyhow::bail!(
            "{}: plots are written as .svg or .png (give one of those names)",
            path.display()
        ),
    }
}
