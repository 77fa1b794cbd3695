//! PSNR against training seconds (log x) as a PNG, one line per scene.

use super::LogRow;
use plotters::prelude::*;
use std::path::Path;

static FONT_REGISTERED: std::sync::Once = std::sync::Once::new();

fn register_font() {
    FONT_REGISTERED.call_once(|| {
        // epaint's bundled Hack font, so plots need no system fonts.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, epaint_default_fonts::HACK_REGULAR);
    });
}

/// The points `m 10^e` in `[lo, hi]` for the mantissas `m` (the labelled 1, 2, 5, or every 1..9 for
/// the grid), ascending. Bound explicitly: plotters' own log-axis points put two labels on one
/// power of ten (the 100 s tick was drawn twice).
fn log_ticks(lo: f64, hi: f64, mantissas: &[u32]) -> Vec<f64> {
    if !(lo > 0.0 && hi >= lo && hi.is_finite()) {
        return vec![];
    }
    let (e0, e1) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    (e0..=e1).flat_map(|e| mantissas.iter().map(move |&m| tick_value(m, e))).filter(|x| (lo..=hi).contains(x)).collect()
}

/// `m 10^e`, rounded to its decimal value (so 3 x 10^-1 is 0.3, not 0.30000000000000004).
fn tick_value(m: u32, e: i32) -> f64 {
    format!("{m}e{e}").parse().expect("a decimal literal")
}

/// A tick's label: the shortest decimal that reads back as the value (`20`, `0.5`).
fn tick_label(x: f64) -> String {
    format!("{x}")
}

/// Write the plot; `title` goes on top.
pub fn plot_psnr_vs_time(path: &Path, rows: &[LogRow], title: &str) -> anyhow::Result<()> {
    register_font();
    let (w, h) = (900u32, 560u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let pts: Vec<&LogRow> = rows.iter().filter(|r| r.seconds > 0.0 && r.test_psnr.is_finite()).collect();
        let (mut x0, mut x1) = pts.iter().fold((f64::INFINITY, 0.0f64), |(a, b), r| (a.min(r.seconds), b.max(r.seconds)));
        if !x0.is_finite() {
            (x0, x1) = (0.1, 1.0);
        }
        let (y0, y1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), r| (a.min(r.test_psnr), b.max(r.test_psnr)));
        let (y0, y1) = if y0.is_finite() { ((y0 - 1.0).floor(), (y1 + 1.0).ceil()) } else { (0.0, 40.0) };
        let (lo, hi) = (x0 * 0.8, x1 * 1.25);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(55)
            .build_cartesian_2d((lo..hi).log_scale().with_key_points(log_ticks(lo, hi, &[1, 2, 5])).with_light_points(log_ticks(lo, hi, &[1, 2, 3, 4, 5, 6, 7, 8, 9])), y0..y1)?;
        chart.configure_mesh().x_desc("training seconds (log)").y_desc("test PSNR (dB)").x_label_formatter(&|x: &f64| tick_label(*x)).label_style(("sans-serif", 15)).draw()?;
        let mut scenes: Vec<&str> = pts.iter().map(|r| r.scene.as_str()).collect();
        scenes.dedup();
        scenes.sort();
        scenes.dedup();
        for (i, s) in scenes.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            let line: Vec<(f64, f64)> = pts.iter().filter(|r| r.scene == *s).map(|r| (r.seconds, r.test_psnr)).collect();
            chart.draw_series(LineSeries::new(line.clone(), color.stroke_width(2)))?.label(s.to_string()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            chart.draw_series(line.iter().map(|&p| Circle::new(p, 3, color.filled())))?;
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).label_font(("sans-serif", 15)).draw()?;
        root.present()?;
    }
    let mut png = Vec::new();
    image::ImageEncoder::write_image(image::codecs::png::PngEncoder::new(&mut png), &buf, w, h, image::ExtendedColorType::Rgb8)?;
    crate::io::atomic_write(path, &png)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_ticks_label_each_value_once() {
        let bold = log_ticks(8.0, 112.5, &[1, 2, 5]);
        assert_eq!(bold, vec![10.0, 20.0, 50.0, 100.0]);
        let labels: Vec<String> = log_ticks(0.08, 750.0, &[1, 2, 5]).into_iter().map(tick_label).collect();
        assert_eq!(labels, ["0.1", "0.2", "0.5", "1", "2", "5", "10", "20", "50", "100", "200", "500"]);
        assert_eq!(log_ticks(30.0, 70.0, &[1, 2, 3, 4, 5, 6, 7, 8, 9]), vec![30.0, 40.0, 50.0, 60.0, 70.0]);
        assert!(log_ticks(0.0, 1.0, &[1]).is_empty());
    }
}
