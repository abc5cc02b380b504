//! The bundled font (DejaVu Sans, Bitstream Vera licence in `assets/`), so that text
//! looks the same on every machine and no system font is needed.

use std::sync::OnceLock;

use ab_glyph::FontRef;

/// The TTF bytes of DejaVu Sans.
pub static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// The bundled font, parsed once.
///
/// The bytes are part of this crate and checked by a test, so parsing cannot fail
/// at run time.
pub fn font() -> &'static FontRef<'static> {
    static FONT: OnceLock<FontRef<'static>> = OnceLock::new();
    FONT.get_or_init(|| {
        FontRef::try_from_slice(FONT_BYTES).expect("bundled DejaVuSans.ttf is a valid font")
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn bundled_font_parses_and_has_latin_glyphs() {
        use ab_glyph::Font;
        let f = super::font();
        assert_ne!(f.glyph_id('M').0, 0);
        assert_ne!(f.glyph_id('×').0, 0);
    }
}
