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
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(55)
            .build_cartesian_2d((x0 * 0.8..x1 * 1.25).log_scale(), y0..y1)?;
        // a log axis gets a label at every minor tick (they crowd between 60 and 100): label only
        // 1, 2 and 5 times a power of ten
        let nice = |x: &f64| {
            let m = x / 10f64.powf(x.log10().floor());
            if [1.0, 2.0, 5.0].iter().any(|k| (m - k).abs() < 1e-6) {
                format!("{x}")
            } else {
                String::new()
            }
        };
        chart.configure_mesh().x_desc("training seconds (log)").y_desc("test PSNR (dB)").x_label_formatter(&nice).label_style(("sans-serif", 15)).draw()?;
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
