//! Render one frame (simulated, or a KITTI .bin) to a bird's-eye PNG coloured
//! by semantic class (simulated) or by height (KITTI), for looking at data.
//!
//! `cargo run --release --example render_frame -- sim OUT.png [SEED] [FRAME]`
//! `cargo run --release --example render_frame -- kitti FRAME.bin OUT.png`

use std::path::Path;

use lidarflow::bench::mcap::read_kitti_bin;
use lidarflow::sim::{SimConfig, Simulator};
use lidarflow::ClassTable;

const SIZE: usize = 800;
const HALF_RANGE: f32 = 50.0;

/// Write an RGB image as a PNG (stored zlib blocks: no compression crate needed).
fn write_png(path: &Path, rgb: &[u8], w: usize, h: usize) -> std::io::Result<()> {
    fn crc(data: &[u8]) -> u32 {
        let mut c = 0xFFFF_FFFFu32;
        for &b in data {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            }
        }
        !c
    }
    fn chunk(out: &mut Vec<u8>, kind: &[u8], data: &[u8]) {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut body = kind.to_vec();
        body.extend_from_slice(data);
        out.extend_from_slice(&body);
        out.extend_from_slice(&crc(&body).to_be_bytes());
    }
    let mut raw = Vec::with_capacity((w * 3 + 1) * h);
    for row in rgb.chunks(w * 3) {
        raw.push(0);
        raw.extend_from_slice(row);
    }
    let mut z = vec![0x78, 0x01];
    for (i, block) in raw.chunks(65_535).enumerate() {
        let last = (i + 1) * 65_535 >= raw.len();
        z.push(last as u8);
        z.extend_from_slice(&(block.len() as u16).to_le_bytes());
        z.extend_from_slice(&(!(block.len() as u16)).to_le_bytes());
        z.extend_from_slice(block);
    }
    let (mut a, mut b) = (1u32, 0u32);
    for &byte in &raw {
        a = (a + byte as u32) % 65_521;
        b = (b + a) % 65_521;
    }
    z.extend_from_slice(&((b << 16) | a).to_be_bytes());
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&(w as u32).to_be_bytes());
    ihdr.extend_from_slice(&(h as u32).to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    chunk(&mut png, b"IHDR", &ihdr);
    chunk(&mut png, b"IDAT", &z);
    chunk(&mut png, b"IEND", &[]);
    std::fs::write(path, png)
}

fn render(x: &[f32], y: &[f32], colour: impl Fn(usize) -> [u8; 3], out: &Path) {
    let mut img = vec![20u8; SIZE * SIZE * 3];
    for i in 0..x.len() {
        let px = ((x[i] + HALF_RANGE) / (2.0 * HALF_RANGE) * SIZE as f32) as isize;
        let py = ((HALF_RANGE - y[i]) / (2.0 * HALF_RANGE) * SIZE as f32) as isize;
        if px >= 0 && py >= 0 && (px as usize) < SIZE && (py as usize) < SIZE {
            let o = (py as usize * SIZE + px as usize) * 3;
            img[o..o + 3].copy_from_slice(&colour(i));
        }
    }
    write_png(out, &img, SIZE, SIZE).expect("write png");
    println!(
        "wrote {} ({} points, ±{HALF_RANGE} m, x to the right)",
        out.display(),
        x.len()
    );
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("sim") => {
            let seed = args.get(2).map_or(0, |s| s.parse().unwrap());
            let k = args.get(3).map_or(0, |s| s.parse().unwrap());
            let classes = ClassTable::default();
            let sim = Simulator::new(
                SimConfig {
                    seed,
                    frames: k + 1,
                    ..Default::default()
                },
                &classes,
            );
            let frame = sim.frame(k);
            let semantic = frame.truth.as_ref().unwrap().semantic.clone().unwrap();
            render(
                &frame.points.x,
                &frame.points.y,
                |i| classes.get(semantic[i]).unwrap().color,
                Path::new(&args[1]),
            );
        }
        Some("kitti") => {
            let cloud = read_kitti_bin(Path::new(&args[1])).expect("read .bin");
            let height = |z: f32| {
                let t = ((z + 2.0) / 4.0).clamp(0.0, 1.0);
                [
                    (255.0 * t) as u8,
                    (255.0 * (1.0 - (2.0 * t - 1.0).abs())) as u8,
                    (255.0 * (1.0 - t)) as u8,
                ]
            };
            render(&cloud.x, &cloud.y, |i| height(cloud.z[i]), Path::new(&args[2]));
        }
        _ => eprintln!("usage: render_frame sim OUT.png [SEED] [FRAME] | render_frame kitti FRAME.bin OUT.png"),
    }
}
