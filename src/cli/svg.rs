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
