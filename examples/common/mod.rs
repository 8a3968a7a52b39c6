//! What the examples share: a bird's-eye PNG of a cloud.

use std::path::Path;

use lidarflow::PointCloud;

/// Pixels per side of the pictures.
pub const SIZE: u32 = 700;

/// A top-down picture of the points within `half` metres of the sensor, each
/// pixel the colour of the last point that falls in it, written as PNG.
pub fn bird_eye_png(cloud: &PointCloud, half: f32, colour: impl Fn(usize) -> [u8; 3], out: &Path) {
    let mut img = vec![16u8; (SIZE * SIZE * 3) as usize];
    for i in 0..cloud.len() {
        let px = ((cloud.x[i] + half) / (2.0 * half) * SIZE as f32) as i64;
        let py = ((half - cloud.y[i]) / (2.0 * half) * SIZE as f32) as i64;
        if (0..SIZE as i64).contains(&px) && (0..SIZE as i64).contains(&py) {
            let o = ((py * SIZE as i64 + px) * 3) as usize;
            img[o..o + 3].copy_from_slice(&colour(i));
        }
    }
    let file = std::fs::File::create(out).expect("create png");
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), SIZE, SIZE);
    enc.set_color(png::ColorType::Rgb);
    enc.set_compression(png::Compression::High);
    enc.write_header().unwrap().write_image_data(&img).unwrap();
    println!("wrote {}", out.display());
}
