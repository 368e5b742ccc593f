//! SVG to PNG with `resvg`, for pictures the project draws as SVG (the
//! simulator's top view): a PNG is what an image viewer, a chat or an
//! issue shows without a browser.

use anyhow::{Context, Result};
use resvg::usvg::{fontdb, FontdbResolver, Options, Resolvers, Tree};

/// Sans-serif faces to draw `font-family="sans-serif"` with, the first one
/// installed (fontdb's own choice, Arial, is rarely on Linux).
const SANS: [&str; 4] = ["DejaVu Sans", "Liberation Sans", "Noto Sans", "FreeSans"];

/// `svg` drawn at its own size as a PNG. Text uses the system's fonts; on a
/// machine without any it is left out (the drawing is not).
///
/// # Errors
/// An SVG that does not parse, or a PNG that cannot be encoded.
pub fn svg_to_png(svg: &str) -> Result<Vec<u8>> {
    let fonts = FontdbResolver::new(|| {
        let mut db = fontdb::Database::new();
        db.load_system_fonts();
        let installed = |want: &str| db.faces().any(|f| f.families.iter().any(|(n, _)| n == want));
        if let Some(family) = SANS.into_iter().find(|f| installed(f)) {
            db.set_sans_serif_family(family);
        }
        db
    });
    let resolvers = Resolvers { font: &fonts, ..Resolvers::default() };
    let tree = Tree::from_str(svg, &Options::default(), &resolvers).context("parsing the SVG")?;
    let size = tree.size().to_int_size();
    let mut pixmap = resvg::tiny_skia::Pixmap::new(size.width(), size.height())
        .with_context(|| format!("a {}×{} picture", size.width(), size.height()))?;
    resvg::render(&tree, resvg::tiny_skia::Transform::identity(), &mut pixmap.as_mut());
    pixmap.encode_png().context("encoding the PNG")
}
