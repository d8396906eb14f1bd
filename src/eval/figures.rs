//! Pictures of an evaluation: the PSNR-against-spp chart as SVG, and the paper's Figure 1
//! as a PNG montage (one crop per spp level as rows; noisy input, each method and the
//! reference as columns, labelled).

use super::font::{draw_text, text_width};
use crate::error::{Error, Result};
use crate::image::{Image, Transfer};
use std::fmt::Write as _;

/// One line of the chart: a method's PSNR at each spp.
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

const COLORS: [&str; 8] = [
    "#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
];

/// An SVG line chart of PSNR (dB) against spp (log₂ axis).
pub fn psnr_chart(title: &str, series: &[Series]) -> String {
    let (w, h, left, right, top, bottom) = (720.0, 440.0, 70.0, 150.0, 40.0, 50.0);
    let pts = series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|p| p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts {
        x0 = x0.min(x.max(1e-9).log2());
        x1 = x1.max(x.max(1e-9).log2());
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 - x0 < 1e-9 {
        x1 = x0 + 1.0;
    }
    let (y0, y1) = ((y0 - 1.0).floor(), (y1 + 1.0).ceil());
    let px = |x: f64| left + (x.max(1e-9).log2() - x0) / (x1 - x0) * (w - left - right);
    let py = |y: f64| top + (y1 - y) / (y1 - y0) * (h - top - bottom);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text x="{}" y="22" text-anchor="middle" font-size="15">{}</text>"#,
        (left + w - right) / 2.0,
        xml(title)
    );
    // grid and axes
    let mut y = y0;
    while y <= y1 + 1e-9 {
        let _ = writeln!(
            s,
            r##"<line x1="{left}" x2="{0}" y1="{1:.1}" y2="{1:.1}" stroke="#ddd"/><text x="{2}" y="{3:.1}" text-anchor="end">{y:.0}</text>"##,
            w - right,
            py(y),
            left - 6.0,
            py(y) + 4.0
        );
        y += ((y1 - y0) / 8.0).ceil().max(1.0);
    }
    let mut e = x0.ceil() as i32;
    while f64::from(e) <= x1 + 1e-9 {
        let xv = 2f64.powi(e);
        let _ = writeln!(
            s,
            r##"<line x1="{0:.1}" x2="{0:.1}" y1="{top}" y2="{1}" stroke="#eee"/><text x="{0:.1}" y="{2}" text-anchor="middle">{3}</text>"##,
            px(xv),
            h - bottom,
            h - bottom + 16.0,
            xv
        );
        e += 1;
    }
    let _ = writeln!(
        s,
        r#"<rect x="{left}" y="{top}" width="{}" height="{}" fill="none" stroke="black"/>"#,
        w - left - right,
        h - top - bottom
    );
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">samples per pixel</text>"#,
        (left + w - right) / 2.0,
        h - 12.0
    );
    let _ = writeln!(
        s,
        r#"<text x="18" y="{}" text-anchor="middle" transform="rotate(-90 18 {})">PSNR (dB)</text>"#,
        (top + h - bottom) / 2.0,
        (top + h - bottom) / 2.0
    );
    for (i, ser) in series.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        let path: Vec<String> = ser
            .points
            .iter()
            .filter(|p| p.1.is_finite())
            .map(|&(x, y)| format!("{:.1},{:.1}", px(x), py(y)))
            .collect();
        let _ = writeln!(
            s,
            r#"<polyline fill="none" stroke="{c}" stroke-width="2" points="{}"/>"#,
            path.join(" ")
        );
        for p in &path {
            let (cx, cy) = p.split_once(',').unwrap_or(("0", "0"));
            let _ = writeln!(s, r#"<circle cx="{cx}" cy="{cy}" r="3" fill="{c}"/>"#);
        }
        let ly = top + 10.0 + 20.0 * i as f64;
        let _ = writeln!(
            s,
            r#"<line x1="{0}" x2="{1}" y1="{ly}" y2="{ly}" stroke="{c}" stroke-width="2"/><text x="{2}" y="{3}">{4}</text>"#,
            w - right + 12.0,
            w - right + 36.0,
            w - right + 42.0,
            ly + 4.0,
            xml(&ser.name)
        );
    }
    s.push_str("</svg>\n");
    s
}

fn xml(t: &str) -> String {
    t.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// A crop rectangle in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Crop {
    pub x: usize,
    pub y: usize,
    pub w: usize,
    pub h: usize,
}

impl std::str::FromStr for Crop {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Crop, String> {
        let v: Vec<usize> = s
            .split(',')
            .map(|p| p.trim().parse::<usize>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| format!("'{s}' is not X,Y,W,H"))?;
        match v[..] {
            [x, y, w, h] if w > 0 && h > 0 => Ok(Crop { x, y, w, h }),
            _ => Err(format!("'{s}' is not X,Y,W,H with W, H > 0")),
        }
    }
}

/// A labelled grid of crops: `rows[r] = (label, cells)`, one cell per column.
pub struct Montage<'a> {
    pub columns: Vec<String>,
    pub rows: Vec<(String, Vec<&'a Image>)>,
}

/// The largest montage magnification.
pub const MAX_ZOOM: usize = 64;
/// The largest montage, in pixels (a figure, not a frame: 300 MB of RGB8 at most).
pub const MAX_MONTAGE_PIXELS: usize = 100_000_000;

/// Renders the montage as an RGB8 buffer, returning `(width, height, pixels)`. A montage
/// larger than [`MAX_MONTAGE_PIXELS`] is refused before anything is allocated.
pub fn render_montage(m: &Montage, crop: Crop, zoom: usize) -> Result<(usize, usize, Vec<u8>)> {
    let scale = 2;
    let gap = 4;
    let label_w = m
        .rows
        .iter()
        .map(|r| text_width(&r.0, scale))
        .max()
        .unwrap_or(0)
        + 2 * gap;
    let too_big = || {
        Error::InvalidParameter(format!(
            "a {}x{} crop at --zoom {zoom} makes a montage of more than {MAX_MONTAGE_PIXELS} pixels: use a smaller --crop or --zoom",
            crop.w, crop.h
        ))
    };
    let (cw, ch) = (
        crop.w.checked_mul(zoom).ok_or_else(too_big)?,
        crop.h.checked_mul(zoom).ok_or_else(too_big)?,
    );
    let col_w = cw.max(
        m.columns
            .iter()
            .map(|c| text_width(c, scale))
            .max()
            .unwrap_or(0),
    );
    let header = 7 * scale + 2 * gap;
    let width = col_w
        .checked_add(gap)
        .and_then(|v| v.checked_mul(m.columns.len()))
        .and_then(|v| v.checked_add(label_w + gap))
        .ok_or_else(too_big)?;
    let height = ch
        .checked_add(gap)
        .and_then(|v| v.checked_mul(m.rows.len()))
        .and_then(|v| v.checked_add(header + gap))
        .ok_or_else(too_big)?;
    if width
        .checked_mul(height)
        .is_none_or(|p| p > MAX_MONTAGE_PIXELS)
    {
        return Err(too_big());
    }
    let mut buf = vec![32u8; 3 * width * height];
    let white = [235, 235, 235];
    for (i, c) in m.columns.iter().enumerate() {
        draw_text(
            &mut buf,
            width,
            label_w + i * (col_w + gap),
            gap,
            c,
            scale,
            white,
        );
    }
    for (r, (label, cells)) in m.rows.iter().enumerate() {
        let y0 = header + r * (ch + gap);
        draw_text(&mut buf, width, gap, y0 + ch / 2 - 7, label, scale, white);
        for (i, img) in cells.iter().enumerate() {
            if crop.x.checked_add(crop.w).is_none_or(|e| e > img.width)
                || crop.y.checked_add(crop.h).is_none_or(|e| e > img.height)
            {
                return Err(Error::InvalidParameter(format!(
                    "--crop {},{},{},{} does not fit in a {}x{} image",
                    crop.x, crop.y, crop.w, crop.h, img.width, img.height
                )));
            }
            let disp = img.to_transfer(Transfer::Srgb255);
            let x0 = label_w + i * (col_w + gap);
            for y in 0..ch {
                for x in 0..cw {
                    let src = (crop.y + y / zoom) * img.width + crop.x + x / zoom;
                    let o = 3 * ((y0 + y) * width + x0 + x);
                    for c in 0..3 {
                        let plane = &disp.color[c.min(disp.color.len() - 1)];
                        buf[o + c] = crate::io::png::quantize8(plane[src]);
                    }
                }
            }
        }
    }
    Ok((width, height, buf))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_montages_are_refused_before_allocating() {
        let img = Image::new(4, 4, vec![vec![0.5; 16]; 3], None, Transfer::Linear).unwrap();
        let m = Montage {
            columns: vec!["a".into()],
            rows: vec![("r".into(), vec![&img])],
        };
        let crop = |x, y, w, h| Crop { x, y, w, h };
        assert!(render_montage(&m, crop(0, 0, 4, 4), 2).is_ok());
        for (c, zoom) in [
            (crop(0, 0, 4, 4), usize::MAX),
            (crop(0, 0, 4, 4), 1 << 20),
            (crop(usize::MAX, 0, 4, 4), 1),
            (crop(0, 0, usize::MAX, 4), 1),
        ] {
            assert!(render_montage(&m, c, zoom).is_err(), "{zoom}");
        }
    }

    #[test]
    fn crop_parses() {
        assert_eq!(
            "1,2,3,4".parse::<Crop>().unwrap(),
            Crop {
                x: 1,
                y: 2,
                w: 3,
                h: 4
            }
        );
        assert!("1,2,3".parse::<Crop>().is_err());
        assert!("1,2,0,4".parse::<Crop>().is_err());
    }

    #[test]
    fn chart_has_a_line_per_series() {
        let s = psnr_chart(
            "t",
            &[
                Series {
                    name: "a".into(),
                    points: vec![(2.0, 20.0), (4.0, 25.0)],
                },
                Series {
                    name: "b<".into(),
                    points: vec![(2.0, 21.0)],
                },
            ],
        );
        assert_eq!(s.matches("<polyline").count(), 2);
        assert!(s.contains("b&lt;"));
        assert!(s.starts_with("<svg"));
    }

    #[test]
    fn montage_places_crops() {
        let img = Image::new(4, 4, vec![vec![200.0; 16]; 3], None, Transfer::Srgb255).unwrap();
        let m = Montage {
            columns: vec!["A".into()],
            rows: vec![("1".into(), vec![&img])],
        };
        let (w, h, buf) = render_montage(
            &m,
            Crop {
                x: 1,
                y: 1,
                w: 2,
                h: 2,
            },
            3,
        )
        .unwrap();
        assert_eq!(buf.len(), 3 * w * h);
        assert!(buf.chunks(3).filter(|p| p == &[200, 200, 200]).count() == 36);
        assert!(render_montage(
            &m,
            Crop {
                x: 3,
                y: 3,
                w: 2,
                h: 2
            },
            1
        )
        .is_err());
    }
}
