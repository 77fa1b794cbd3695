//! Dev probe: time of an occupancy refresh's grid update (threshold + free distances) on a 64^3
//! grid with a sphere shell occupied.
use cnerf::dataset::Aabb;
use cnerf::volume::Occupancy;
use std::time::Instant;

fn main() {
    let n = 64;
    let mut occ = Occupancy::full(n, Aabb::cube(1.0));
    let sigma: Vec<f32> = (0..n * n * n)
        .map(|i| {
            let (x, y, z) = ((i % n) as f32, ((i / n) % n) as f32, (i / (n * n)) as f32);
            let r = ((x - 32.0).powi(2) + (y - 30.0).powi(2) + (z - 33.0).powi(2)).sqrt();
            if (r - 12.0).abs() < 1.0 { 100.0 } else { 0.0 }
        })
        .collect();
    for _ in 0..3 {
        let t = Instant::now();
        let reps = 50;
        for _ in 0..reps {
            occ.update_strided(&sigma, 1, 0, 0.0, 1.0);
        }
        println!("update_strided 64^3: {:.3} ms", t.elapsed().as_secs_f64() * 1e3 / reps as f64);
    }
    println!("checksum {}", occ.free.iter().map(|&v| v as u64).sum::<u64>());
}
