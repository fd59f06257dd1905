//! The embedded chart font (DejaVu Sans), registered with plotters once per process.

use std::sync::OnceLock;

use plotters::style::FontStyle;

/// DejaVu Sans 2.37 (Bitstream Vera licence + public-domain DejaVu changes, see assets/DejaVuSans-LICENSE.txt).
static DEJAVU_SANS: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// The font family name charts ask for; plotters' own default labels use it too.
pub(crate) const FAMILY: &str = "sans-serif";

/// Registers the embedded font under [`FAMILY`]; returns false when the font could not be parsed.
pub(crate) fn ensure_registered() -> bool {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, DEJAVU_SANS).is_ok()
    })
}
