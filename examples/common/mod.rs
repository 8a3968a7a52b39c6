//! What the examples share: a bird's-eye PNG of a cloud, with boxes drawn over it.
// Each example includes this module and uses a part of it.
#![allow(dead_code)]

use std::path::Path;

use lidarflow::frame::Box3;
use lidarflow::PointCloud;

/// Pixels per side of the pictures.
pub const SIZE: u32 = 700;

/// A top-down picture of the points within `half` metres of the sensor, each
/// pixel the colour of the last point that falls in it, written as PNG.
pub fn bird_eye_png(cloud: &PointCloud, half: f32, colour: impl Fn(usize) -> [u8; 3], out: &Path) {
    write_png(&bird_eye_image(cloud, half, colour), out);
}

/// The picture of [`bird_eye_png`] as RGB bytes, `SIZE` × `SIZE`.
pub fn bird_eye_image(cloud: &PointCloud, half: f32, colour: impl Fn(usize) -> [u8; 3]) -> Vec<u8> {
    let mut img = vec![16u8; (SIZE * SIZE * 3) as usize];
    for i in 0..cloud.len() {
        if let Some(o) = pixel(cloud.x[i], cloud.y[i], half) {
            img[o..o + 3].copy_from_slice(&colour(i));
        }
    }
    img
}

/// The byte offset of the pixel showing (x, y), if it is in the picture.
fn pixel(x: f32, y: f32, half: f32) -> Option<usize> {
    let px = ((x + half) / (2.0 * half) * SIZE as f32) as i64;
    let py = ((half - y) / (2.0 * half) * SIZE as f32) as i64;
    let inside = (0..SIZE as i64).contains(&px) && (0..SIZE as i64).contains(&py);
    inside.then(|| ((py * SIZE as i64 + px) * 3) as usize)
}

/// Draw each box's bird's-eye outline in `colour(box)`, its front edge (the
/// heading, along the box's +x) in white.
pub fn draw_boxes(img: &mut [u8], half: f32, boxes: &[Box3], colour: impl Fn(&Box3) -> [u8; 3]) {
    for b in boxes {
        let (s, c) = b.yaw.sin_cos();
        let corner = |l: f32, w: f32| {
            let (dx, dy) = (l * b.size[0] / 2.0, w * b.size[1] / 2.0);
            (b.center[0] + c * dx - s * dy, b.center[1] + s * dx + c * dy)
        };
        let corners = [
            corner(1.0, 1.0),
            corner(-1.0, 1.0),
            corner(-1.0, -1.0),
            corner(1.0, -1.0),
        ];
        for k in 0..4 {
            let edge_colour = if k == 3 { [255, 255, 255] } else { colour(b) };
            let (a, z) = (corners[k], corners[(k + 1) % 4]);
            // One dot per ~2 cm of edge: dense enough at 700 px over 100 m.
            let steps = (((z.0 - a.0).hypot(z.1 - a.1)) / 0.02).ceil().max(1.0) as usize;
            for t in 0..=steps {
                let f = t as f32 / steps as f32;
                if let Some(o) = pixel(a.0 + f * (z.0 - a.0), a.1 + f * (z.1 - a.1), half) {
                    img[o..o + 3].copy_from_slice(&edge_colour);
                }
            }
        }
    }
}

/// Write RGB bytes, `SIZE` × `SIZE`, as a PNG.
pub fn write_png(img: &[u8], out: &Path) {
    let file = std::fs::File::create(out).expect("create png");
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), SIZE, SIZE);
    enc.set_color(png::ColorType::Rgb);
    enc.set_compression(png::Compression::High);
    enc.write_header().unwrap().write_image_data(img).unwrap();
    println!("wrote {}", out.display());
}
