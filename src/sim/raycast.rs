//! Ray casting against the scene: a uniform grid over xy with a 2D DDA walk,
//! large ground planes tested for every ray, closed-form intersections.

use super::scene::{Primitive, Shape};

/// The nearest surface along a ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance along the (unit) ray.
    pub t: f32,
    /// Index of the primitive hit.
    pub prim: u32,
    /// Unit surface normal facing the ray.
    pub normal: [f32; 3],
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

const EPS: f32 = 1e-4;

/// Intersect a unit ray with one shape.
pub fn intersect(shape: &Shape, o: [f32; 3], d: [f32; 3]) -> Option<(f32, [f32; 3])> {
    match *shape {
        Shape::Plane { n, d: offset, rect } => {
            let denom = dot(n, d);
            if denom.abs() < 1e-9 {
                return None;
            }
            let t = (offset - dot(n, o)) / denom;
            let (x, y) = (o[0] + t * d[0], o[1] + t * d[1]);
            (t > EPS && x >= rect[0] && x <= rect[2] && y >= rect[1] && y <= rect[3])
                .then(|| (t, if denom > 0.0 { [-n[0], -n[1], -n[2]] } else { n }))
        }
        Shape::Sphere { c, r } => {
            let oc = [o[0] - c[0], o[1] - c[1], o[2] - c[2]];
            let b = dot(oc, d);
            let disc = b * b - (dot(oc, oc) - r * r);
            if disc < 0.0 {
                return None;
            }
            let s = disc.sqrt();
            let t = if -b - s > EPS { -b - s } else { -b + s };
            (t > EPS).then(|| {
                let p = [oc[0] + t * d[0], oc[1] + t * d[1], oc[2] + t * d[2]];
                (t, [p[0] / r, p[1] / r, p[2] / r])
            })
        }
        Shape::Cylinder { c, r, z0, z1 } => {
            let (ox, oy) = (o[0] - c[0], o[1] - c[1]);
            let mut best: Option<(f32, [f32; 3])> = None;
            let a = d[0] * d[0] + d[1] * d[1];
            if a > 1e-12 {
                let b = ox * d[0] + oy * d[1];
                let disc = b * b - a * (ox * ox + oy * oy - r * r);
                if disc >= 0.0 {
                    let t = (-b - disc.sqrt()) / a;
                    let z = o[2] + t * d[2];
                    if t > EPS && z >= z0 && z <= z1 {
                        best = Some((t, [(ox + t * d[0]) / r, (oy + t * d[1]) / r, 0.0]));
                    }
                }
            }
            if d[2] < -1e-9 {
                let t = (z1 - o[2]) / d[2];
                let (x, y) = (ox + t * d[0], oy + t * d[1]);
                if t > EPS && x * x + y * y <= r * r && best.is_none_or(|(bt, _)| t < bt) {
                    best = Some((t, [0.0, 0.0, 1.0]));
                }
            }
            best
        }
        Shape::Box { c, h, yaw } => {
            let (s, k) = yaw.sin_cos();
            let p = [o[0] - c[0], o[1] - c[1], o[2] - c[2]];
            let lo = [k * p[0] + s * p[1], -s * p[0] + k * p[1], p[2]];
            let ld = [k * d[0] + s * d[1], -s * d[0] + k * d[1], d[2]];
            let (mut t_near, mut t_far, mut axis, mut sign) = (f32::NEG_INFINITY, f32::INFINITY, 0, 1.0f32);
            for i in 0..3 {
                if ld[i].abs() < 1e-12 {
                    if lo[i].abs() > h[i] {
                        return None;
                    }
                    continue;
                }
                let inv = 1.0 / ld[i];
                let (mut t1, mut t2) = ((-h[i] - lo[i]) * inv, (h[i] - lo[i]) * inv);
                let mut face = -1.0;
                if t1 > t2 {
                    std::mem::swap(&mut t1, &mut t2);
                    face = 1.0;
                }
                if t1 > t_near {
                    t_near = t1;
                    axis = i;
                    sign = face;
                }
                t_far = t_far.min(t2);
                if t_near > t_far {
                    return None;
                }
            }
            if t_far < EPS || t_near < EPS {
                return None; // behind, or the origin is inside
            }
            let mut ln = [0.0f32; 3];
            ln[axis] = sign;
            Some((t_near, [k * ln[0] - s * ln[1], s * ln[0] + k * ln[1], ln[2]]))
        }
    }
}

/// The scene prepared for casting: a grid of primitive indices over xy.
pub struct Grid {
    prims: Vec<Primitive>,
    /// Primitives tested by every ray (large planes).
    always: Vec<u32>,
    origin: [f32; 2],
    cell: f32,
    nx: usize,
    ny: usize,
    /// Cell `i` holds `indices[offsets[i]..offsets[i + 1]]`.
    offsets: Vec<u32>,
    indices: Vec<u32>,
}

impl Grid {
    /// Index the primitives within `radius` of `center` in cells of `cell` metres.
    pub fn build(all: Vec<Primitive>, center: [f32; 2], radius: f32, cell: f32) -> Self {
        let origin = [center[0] - radius, center[1] - radius];
        let n = (2.0 * radius / cell).ceil() as usize;
        let mut prims = Vec::new();
        let mut always = Vec::new();
        let mut spans = Vec::new();
        for p in all {
            let [lo, hi] = p.shape.bounds();
            if hi[0] < origin[0]
                || hi[1] < origin[1]
                || lo[0] > origin[0] + 2.0 * radius
                || lo[1] > origin[1] + 2.0 * radius
            {
                continue;
            }
            let id = prims.len() as u32;
            if matches!(p.shape, Shape::Plane { .. }) {
                always.push(id);
            } else {
                let cell_of = |v: f32, o: f32| (((v - o) / cell).floor().max(0.0) as usize).min(n - 1);
                spans.push((
                    id,
                    cell_of(lo[0], origin[0]),
                    cell_of(hi[0], origin[0]),
                    cell_of(lo[1], origin[1]),
                    cell_of(hi[1], origin[1]),
                ));
            }
            prims.push(p);
        }
        let mut counts = vec![0u32; n * n + 1];
        for &(_, x0, x1, y0, y1) in &spans {
            for y in y0..=y1 {
                for x in x0..=x1 {
                    counts[y * n + x + 1] += 1;
                }
            }
        }
        for i in 1..counts.len() {
            counts[i] += counts[i - 1];
        }
        let mut fill = counts.clone();
        let mut indices = vec![0u32; counts[n * n] as usize];
        for &(id, x0, x1, y0, y1) in &spans {
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let slot = &mut fill[y * n + x];
                    indices[*slot as usize] = id;
                    *slot += 1;
                }
            }
        }
        Self {
            prims,
            always,
            origin,
            cell,
            nx: n,
            ny: n,
            offsets: counts,
            indices,
        }
    }

    /// The primitive with this index.
    pub fn prim(&self, i: u32) -> &Primitive {
        &self.prims[i as usize]
    }

    /// The nearest hit found by testing every primitive: the reference the grid is measured against.
    pub fn cast_brute(&self, o: [f32; 3], d: [f32; 3], max_t: f32) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        for (id, p) in self.prims.iter().enumerate() {
            if let Some((t, normal)) = intersect(&p.shape, o, d) {
                if t <= max_t && best.is_none_or(|b| t < b.t) {
                    best = Some(Hit {
                        t,
                        prim: id as u32,
                        normal,
                    });
                }
            }
        }
        best
    }

    /// Primitives indexed.
    pub fn len(&self) -> usize {
        self.prims.len()
    }

    /// Whether no primitive is indexed.
    pub fn is_empty(&self) -> bool {
        self.prims.is_empty()
    }

    /// The nearest hit within `max_t` along the unit ray `o + t·d`.
    pub fn cast(&self, o: [f32; 3], d: [f32; 3], max_t: f32) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let consider = |id: u32, best: &mut Option<Hit>| {
            if let Some((t, normal)) = intersect(&self.prims[id as usize].shape, o, d) {
                if t <= max_t && best.is_none_or(|b| t < b.t) {
                    *best = Some(Hit { t, prim: id, normal });
                }
            }
        };
        for &id in &self.always {
            consider(id, &mut best);
        }
        // 2D DDA over the cells the ray's xy projection crosses.
        let (gx, gy) = ((o[0] - self.origin[0]) / self.cell, (o[1] - self.origin[1]) / self.cell);
        if gx < 0.0 || gy < 0.0 || gx >= self.nx as f32 || gy >= self.ny as f32 {
            return best;
        }
        let (mut ix, mut iy) = (gx as isize, gy as isize);
        let step = |v: f32| if v > 0.0 { 1isize } else { -1 };
        let (sx, sy) = (step(d[0]), step(d[1]));
        let next = |i: isize, s: isize, g: f32, dv: f32| {
            if dv.abs() < 1e-12 {
                f32::INFINITY
            } else {
                let boundary = if s > 0 { (i + 1) as f32 } else { i as f32 };
                (boundary - g) * self.cell / dv
            }
        };
        let (mut tx, mut ty) = (next(ix, sx, gx, d[0]), next(iy, sy, gy, d[1]));
        let (dx, dy) = (
            if d[0].abs() < 1e-12 {
                f32::INFINITY
            } else {
                self.cell / d[0].abs()
            },
            if d[1].abs() < 1e-12 {
                f32::INFINITY
            } else {
                self.cell / d[1].abs()
            },
        );
        loop {
            let cell = iy as usize * self.nx + ix as usize;
            for &id in &self.indices[self.offsets[cell] as usize..self.offsets[cell + 1] as usize] {
                consider(id, &mut best);
            }
            let exit = tx.min(ty);
            if best.is_some_and(|b| b.t <= exit) || exit > max_t {
                return best;
            }
            if tx < ty {
                ix += sx;
                tx += dx;
            } else {
                iy += sy;
                ty += dy;
            }
            if ix < 0 || iy < 0 || ix >= self.nx as isize || iy >= self.ny as isize {
                return best;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_intersections() {
        let down = [0.0, 0.0, -1.0];
        let ground = Shape::Plane {
            n: [0.0, 0.0, 1.0],
            d: 0.0,
            rect: [-1.0, -1.0, 1.0, 1.0],
        };
        assert_eq!(intersect(&ground, [0.0, 0.0, 2.0], down).unwrap().0, 2.0);
        assert!(
            intersect(&ground, [5.0, 0.0, 2.0], down).is_none(),
            "outside its rectangle"
        );
        let sphere = Shape::Sphere {
            c: [10.0, 0.0, 0.0],
            r: 1.0,
        };
        let (t, n) = intersect(&sphere, [0.0; 3], [1.0, 0.0, 0.0]).unwrap();
        assert!((t - 9.0).abs() < 1e-5 && (n[0] + 1.0).abs() < 1e-5);
        let cyl = Shape::Cylinder {
            c: [5.0, 0.0],
            r: 0.5,
            z0: 0.0,
            z1: 2.0,
        };
        assert!((intersect(&cyl, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]).unwrap().0 - 4.5).abs() < 1e-5);
        assert!(
            intersect(&cyl, [0.0, 0.0, 3.0], [1.0, 0.0, 0.0]).is_none(),
            "above the top"
        );
        let (t, n) = intersect(&cyl, [5.0, 0.0, 5.0], down).unwrap();
        assert!((t - 3.0).abs() < 1e-5 && n == [0.0, 0.0, 1.0], "top cap");
        // A box turned by 90°: its 4 m length lies along y.
        let b = Shape::Box {
            c: [0.0, 10.0, 0.0],
            h: [2.0, 0.5, 1.0],
            yaw: std::f32::consts::FRAC_PI_2,
        };
        let (t, n) = intersect(&b, [0.0, 0.0, 0.0], [0.0, 1.0, 0.0]).unwrap();
        assert!((t - 8.0).abs() < 1e-4 && (n[1] + 1.0).abs() < 1e-4, "{t} {n:?}");
    }

    #[test]
    fn grid_finds_the_nearest_of_many() {
        let prims: Vec<Primitive> = (0..50)
            .map(|i| Primitive {
                shape: Shape::Sphere {
                    c: [3.0 + i as f32 * 2.0, 0.0, 0.0],
                    r: 0.5,
                },
                class: 1,
                instance: i,
                reflectivity: 0.5,
            })
            .collect();
        let grid = Grid::build(prims.clone(), [0.0, 0.0], 130.0, 4.0);
        let hit = grid.cast([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 120.0).unwrap();
        assert_eq!(grid.prim(hit.prim).instance, 0);
        assert!((hit.t - 2.5).abs() < 1e-5);
        let hit = grid.cast([200.0 - 130.0, 0.0, 0.0], [-1.0, 0.0, 0.0], 120.0).unwrap();
        assert_eq!(grid.prim(hit.prim).instance, 33, "the nearest from the other side");
        for k in 0..200 {
            let a = k as f32 * 0.031;
            let (o, d) = ([1.0, 0.5, 0.2], [a.cos() * 0.99, a.sin() * 0.99, 0.141]);
            assert_eq!(
                grid.cast(o, d, 120.0).map(|h| h.prim),
                grid.cast_brute(o, d, 120.0).map(|h| h.prim),
                "ray {k}"
            );
        }
    }
}
