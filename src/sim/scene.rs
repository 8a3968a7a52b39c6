//! The procedural urban street: analytic primitives, each with a semantic
//! class, an instance id (things only) and a material reflectivity.

use crate::frame::{Box3, ClassTable};
use crate::rng::Rng;

/// A surface the rays can hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// The plane `n·p = d`, hit only inside the xy rectangle `[x0, x1] × [y0, y1]`.
    Plane {
        /// Unit normal.
        n: [f32; 3],
        /// Offset.
        d: f32,
        /// xy extent `[x0, y0, x1, y1]`.
        rect: [f32; 4],
    },
    /// A box rotated by `yaw` about +z.
    Box {
        /// Centre.
        c: [f32; 3],
        /// Half extents in the box's own axes.
        h: [f32; 3],
        /// Rotation about +z.
        yaw: f32,
    },
    /// A vertical cylinder from `z0` to `z1`, closed at the top.
    Cylinder {
        /// Axis position in xy.
        c: [f32; 2],
        /// Radius.
        r: f32,
        /// Bottom.
        z0: f32,
        /// Top.
        z1: f32,
    },
    /// A sphere.
    Sphere {
        /// Centre.
        c: [f32; 3],
        /// Radius.
        r: f32,
    },
}

impl Shape {
    /// Axis-aligned bounds `[min, max]`.
    pub fn bounds(&self) -> [[f32; 3]; 2] {
        match *self {
            Shape::Plane { n, d, rect } => {
                // z over the rectangle's corners.
                let z = |x: f32, y: f32| {
                    if n[2].abs() > 1e-6 {
                        (d - n[0] * x - n[1] * y) / n[2]
                    } else {
                        0.0
                    }
                };
                let zs = [
                    z(rect[0], rect[1]),
                    z(rect[2], rect[1]),
                    z(rect[0], rect[3]),
                    z(rect[2], rect[3]),
                ];
                let lo = zs.iter().copied().fold(f32::INFINITY, f32::min);
                let hi = zs.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                [[rect[0], rect[1], lo], [rect[2], rect[3], hi]]
            }
            Shape::Box { c, h, yaw } => {
                let (s, k) = yaw.sin_cos();
                let ex = (h[0] * k).abs() + (h[1] * s).abs();
                let ey = (h[0] * s).abs() + (h[1] * k).abs();
                [[c[0] - ex, c[1] - ey, c[2] - h[2]], [c[0] + ex, c[1] + ey, c[2] + h[2]]]
            }
            Shape::Cylinder { c, r, z0, z1 } => [[c[0] - r, c[1] - r, z0], [c[0] + r, c[1] + r, z1]],
            Shape::Sphere { c, r } => [[c[0] - r, c[1] - r, c[2] - r], [c[0] + r, c[1] + r, c[2] + r]],
        }
    }
}

/// One primitive of the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Primitive {
    /// Geometry.
    pub shape: Shape,
    /// Semantic class id.
    pub class: u16,
    /// Instance id (0 for stuff).
    pub instance: u32,
    /// Diffuse reflectivity in [0, 1].
    pub reflectivity: f32,
}

/// A thing (object with an instance id) and its box in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thing {
    /// Instance id.
    pub instance: u32,
    /// Class id.
    pub class: u16,
    /// Box in world coordinates at t = 0.
    pub bbox: Box3,
    /// Velocity along the box's heading, m/s.
    pub speed: f32,
    /// Index of the thing's first primitive and their count.
    pub parts: (usize, usize),
}

/// The static layout of the street and its objects.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Static primitives (ground, buildings, vegetation, poles, ...).
    pub stuff: Vec<Primitive>,
    /// Primitives of things, in their pose at t = 0.
    pub thing_parts: Vec<Primitive>,
    /// The things.
    pub things: Vec<Thing>,
}

/// Half width of the road: two lanes and a parking strip each side.
pub const ROAD_HALF: f32 = 5.5;
/// Road slope along x.
pub const SLOPE: f32 = 0.01;
/// Camber: the road falls by this much per metre from its crown.
pub const CAMBER: f32 = 0.02;
/// Curb height.
pub const CURB: f32 = 0.15;
/// Outer edge of the sidewalks.
pub const SIDEWALK_OUT: f32 = 8.5;

/// Road height at (x, y) within the road.
pub fn road_z(x: f32, y: f32) -> f32 {
    SLOPE * x - CAMBER * y.abs()
}

/// Ground height (road, sidewalk or terrain) at (x, y), for placing objects.
pub fn ground_z(x: f32, y: f32) -> f32 {
    let edge = road_z(x, ROAD_HALF);
    if y.abs() <= ROAD_HALF {
        road_z(x, y)
    } else if y.abs() <= SIDEWALK_OUT {
        edge + CURB
    } else {
        edge + CURB + 0.03 * (y.abs() - SIDEWALK_OUT)
    }
}

/// A plane through a point with a normal (normalised here), clipped to a rectangle.
fn plane(n: [f32; 3], p: [f32; 3], rect: [f32; 4]) -> Shape {
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    let n = [n[0] / len, n[1] / len, n[2] / len];
    Shape::Plane {
        n,
        d: n[0] * p[0] + n[1] * p[1] + n[2] * p[2],
        rect,
    }
}

struct Builder<'a> {
    classes: &'a ClassTable,
    rng: Rng,
    scene: Scene,
    next_instance: u32,
}

impl Builder<'_> {
    fn class(&self, name: &str) -> u16 {
        self.classes
            .id(name)
            .unwrap_or_else(|| panic!("class table has no '{name}'"))
    }

    fn stuff(&mut self, shape: Shape, class: &str, reflectivity: f32) {
        let class = self.class(class);
        self.scene.stuff.push(Primitive {
            shape,
            class,
            instance: 0,
            reflectivity,
        });
    }

    /// A thing made of `parts` (shape, class name, reflectivity), with its box.
    fn thing(&mut self, class: &str, bbox: Box3, speed: f32, parts: &[(Shape, &str, f32)]) {
        self.next_instance += 1;
        let instance = self.next_instance;
        let start = self.scene.thing_parts.len();
        for (shape, part_class, reflectivity) in parts {
            let class = self.class(part_class);
            self.scene.thing_parts.push(Primitive {
                shape: *shape,
                class,
                instance,
                reflectivity: *reflectivity,
            });
        }
        let class = self.class(class);
        self.scene.things.push(Thing {
            instance,
            class,
            bbox: Box3 {
                class,
                instance,
                ..bbox
            },
            speed,
            parts: (start, parts.len()),
        });
    }

    fn ground(&mut self, x0: f32, x1: f32) {
        let g = |x: f32, y: f32| [x, y, road_z(x, y)];
        // Road: two halves falling away from the crown.
        self.stuff(
            plane([-SLOPE, CAMBER, 1.0], g(0.0, 0.0), [x0, 0.0, x1, ROAD_HALF]),
            "road",
            0.3,
        );
        self.stuff(
            plane([-SLOPE, -CAMBER, 1.0], g(0.0, 0.0), [x0, -ROAD_HALF, x1, 0.0]),
            "road",
            0.3,
        );
        for side in [-1.0f32, 1.0] {
            let edge = road_z(0.0, ROAD_HALF) + CURB;
            let (y_lo, y_hi) = if side > 0.0 {
                (ROAD_HALF, SIDEWALK_OUT)
            } else {
                (-SIDEWALK_OUT, -ROAD_HALF)
            };
            self.stuff(
                plane([-SLOPE, 0.0, 1.0], [0.0, 0.0, edge], [x0, y_lo, x1, y_hi]),
                "sidewalk",
                0.4,
            );
            // The curb's face, in 20 m pieces so the grid stays fine.
            let mut x = x0;
            while x < x1 {
                let len = 20.0f32.min(x1 - x);
                let cx = x + len / 2.0;
                let zc = road_z(cx, ROAD_HALF) + CURB / 2.0;
                self.stuff(
                    Shape::Box {
                        c: [cx, side * (ROAD_HALF + 0.05), zc],
                        h: [len / 2.0, 0.05, CURB / 2.0 + 0.02],
                        yaw: 0.0,
                    },
                    "sidewalk",
                    0.4,
                );
                x += len;
            }
            // Terrain rising gently away from the street.
            let (t_lo, t_hi) = if side > 0.0 {
                (SIDEWALK_OUT, 60.0)
            } else {
                (-60.0, -SIDEWALK_OUT)
            };
            let p = [0.0, side * SIDEWALK_OUT, edge];
            self.stuff(
                plane([-SLOPE, -side * 0.03, 1.0], p, [x0, t_lo, x1, t_hi]),
                "terrain",
                0.45,
            );
        }
    }

    fn buildings(&mut self, x0: f32, x1: f32) {
        for side in [-1.0f32, 1.0] {
            let mut x = x0 + self.rng.range(0.0, 10.0);
            while x < x1 {
                let len = self.rng.range(10.0, 28.0);
                let height = self.rng.range(6.0, 20.0);
                let setback = self.rng.range(10.5, 16.0);
                let depth = 10.0;
                let z0 = ground_z(x, side * setback);
                let cy = side * (setback + depth / 2.0);
                self.stuff(
                    Shape::Box {
                        c: [x + len / 2.0, cy, z0 + height / 2.0],
                        h: [len / 2.0, depth / 2.0, height / 2.0],
                        yaw: 0.0,
                    },
                    "building",
                    0.45,
                );
                // A recess or a protrusion on part of the facade.
                if self.rng.chance(0.6) {
                    let w = len * self.rng.range(0.2, 0.4);
                    let at = x + self.rng.range(0.0, len - w);
                    let out = self.rng.range(0.4, 1.2);
                    let h = height * self.rng.range(0.3, 0.9);
                    let c = [at + w / 2.0, side * (setback - out / 2.0), z0 + h / 2.0];
                    self.stuff(
                        Shape::Box {
                            c,
                            h: [w / 2.0, out / 2.0, h / 2.0],
                            yaw: 0.0,
                        },
                        "building",
                        0.5,
                    );
                }
                let gap = self.rng.range(3.0, 12.0);
                if gap > 6.0 && self.rng.chance(0.7) {
                    // A fence across the gap.
                    let fy = side * (setback + 1.0);
                    let c = [x + len + gap / 2.0, fy, ground_z(x + len, fy) + 0.65];
                    self.stuff(
                        Shape::Box {
                            c,
                            h: [gap / 2.0, 0.04, 0.65],
                            yaw: 0.0,
                        },
                        "fence",
                        0.45,
                    );
                }
                x += len + gap;
            }
        }
    }

    fn street_furniture(&mut self, x0: f32, x1: f32) {
        for side in [-1.0f32, 1.0] {
            let mut x = x0 + self.rng.range(0.0, 20.0);
            while x < x1 {
                let y = side * (ROAD_HALF + 0.7);
                let z = ground_z(x, y);
                let h = self.rng.range(4.0, 8.0);
                let r = self.rng.range(0.08, 0.15);
                self.stuff(
                    Shape::Cylinder {
                        c: [x, y],
                        r,
                        z0: z,
                        z1: z + h,
                    },
                    "pole",
                    0.55,
                );
                if self.rng.chance(0.5) {
                    let c = [x, y - side * 0.1, z + self.rng.range(2.2, 3.0)];
                    self.stuff(
                        Shape::Box {
                            c,
                            h: [0.3, 0.03, 0.3],
                            yaw: 0.0,
                        },
                        "traffic-sign",
                        0.9,
                    );
                }
                x += self.rng.range(18.0, 35.0);
            }
            // Trees and bushes on the outer sidewalk and the terrain.
            let mut x = x0 + self.rng.range(0.0, 10.0);
            while x < x1 {
                let y = side * self.rng.range(SIDEWALK_OUT - 0.8, 11.0);
                let z = ground_z(x, y);
                if self.rng.chance(0.7) {
                    let trunk_h = self.rng.range(1.8, 3.2);
                    let r = self.rng.range(0.12, 0.3);
                    self.stuff(
                        Shape::Cylinder {
                            c: [x, y],
                            r,
                            z0: z,
                            z1: z + trunk_h,
                        },
                        "trunk",
                        0.4,
                    );
                    let crown = self.rng.range(1.2, 2.4);
                    for _ in 0..4 + self.rng.below(4) {
                        let c = [
                            x + self.rng.range(-1.0, 1.0) * crown * 0.6,
                            y + self.rng.range(-1.0, 1.0) * crown * 0.6,
                            z + trunk_h + crown * self.rng.range(0.5, 1.3),
                        ];
                        let r = crown * self.rng.range(0.55, 0.9);
                        self.stuff(Shape::Sphere { c, r }, "vegetation", 0.5);
                    }
                } else {
                    for _ in 0..1 + self.rng.below(3) {
                        let r = self.rng.range(0.35, 0.8);
                        let c = [
                            x + self.rng.range(-0.8, 0.8),
                            y + self.rng.range(-0.5, 0.5),
                            z + r * 0.6,
                        ];
                        self.stuff(Shape::Sphere { c, r }, "vegetation", 0.5);
                    }
                }
                x += self.rng.range(5.0, 12.0);
            }
        }
    }

    fn car(&mut self, x: f32, y: f32, yaw: f32, speed: f32) {
        let l = self.rng.range(3.8, 4.9);
        let w = self.rng.range(1.65, 1.95);
        let body_h = self.rng.range(0.75, 0.95);
        let cabin_h = self.rng.range(0.45, 0.6);
        let z = ground_z(x, y);
        let clearance = 0.25;
        let (s, k) = yaw.sin_cos();
        let back = 0.1 * l;
        let cabin = [x - back * k, y - back * s, z + clearance + body_h + cabin_h / 2.0];
        let height = clearance + body_h + cabin_h;
        let bbox = Box3 {
            center: [x, y, z + height / 2.0],
            size: [l, w, height],
            yaw,
            class: 0,
            score: 1.0,
            instance: 0,
        };
        let refl = self.rng.range(0.45, 0.9);
        let parts = [
            (
                Shape::Box {
                    c: [x, y, z + clearance + body_h / 2.0],
                    h: [l / 2.0, w / 2.0, body_h / 2.0],
                    yaw,
                },
                "car",
                refl,
            ),
            (
                Shape::Box {
                    c: cabin,
                    h: [l * 0.28, w * 0.44, cabin_h / 2.0],
                    yaw,
                },
                "car",
                refl * 0.6,
            ),
        ];
        self.thing("car", bbox, speed, &parts);
    }

    fn person(&mut self, x: f32, y: f32, speed: f32, yaw: f32) {
        let z = ground_z(x, y);
        let h = self.rng.range(1.55, 1.9);
        let bbox = Box3 {
            center: [x, y, z + h / 2.0],
            size: [0.6, 0.6, h],
            yaw,
            class: 0,
            score: 1.0,
            instance: 0,
        };
        let parts = [
            (
                Shape::Cylinder {
                    c: [x, y],
                    r: 0.22,
                    z0: z,
                    z1: z + h - 0.28,
                },
                "person",
                0.45,
            ),
            (
                Shape::Sphere {
                    c: [x, y, z + h - 0.13],
                    r: 0.13,
                },
                "person",
                0.45,
            ),
        ];
        self.thing("person", bbox, speed, &parts);
    }

    fn cyclist(&mut self, x: f32, y: f32, yaw: f32, speed: f32) {
        let z = ground_z(x, y);
        let (s, k) = yaw.sin_cos();
        let bbox = Box3 {
            center: [x, y, z + 0.85],
            size: [1.8, 0.6, 1.7],
            yaw,
            class: 0,
            score: 1.0,
            instance: 0,
        };
        let parts = [
            (
                Shape::Box {
                    c: [x, y, z + 0.45],
                    h: [0.85, 0.05, 0.42],
                    yaw,
                },
                "bicyclist",
                0.6,
            ),
            (
                Shape::Cylinder {
                    c: [x - 0.1 * k, y - 0.1 * s],
                    r: 0.2,
                    z0: z + 0.8,
                    z1: z + 1.5,
                },
                "bicyclist",
                0.45,
            ),
            (
                Shape::Sphere {
                    c: [x - 0.1 * k, y - 0.1 * s, z + 1.6],
                    r: 0.12,
                },
                "bicyclist",
                0.45,
            ),
        ];
        self.thing("bicyclist", bbox, speed, &parts);
    }

    fn traffic(&mut self, x0: f32, x1: f32) {
        let pi = std::f32::consts::PI;
        let mut x = x0 + self.rng.range(0.0, 8.0);
        while x < x1 {
            // Parked cars along both edges, some parked at an angle.
            let side = if self.rng.chance(0.5) { 1.0 } else { -1.0 };
            if self.rng.chance(0.15) {
                let yaw = side * self.rng.range(0.3, 0.7);
                self.car(x, side * (ROAD_HALF - 1.3), yaw, 0.0);
            } else {
                let turned = if self.rng.chance(0.2) { pi } else { 0.0 };
                let yaw = self.rng.range(-0.06, 0.06) + turned;
                self.car(x, side * (ROAD_HALF - 0.95), yaw, 0.0);
            }
            x += self.rng.range(7.0, 22.0);
        }
        // Oncoming traffic in the left lane, traffic ahead in the ego lane.
        let mut x = x0 + 20.0;
        while x < x1 + 200.0 {
            let speed = self.rng.range(7.0, 12.0);
            self.car(x, 1.75, pi, speed);
            x += self.rng.range(25.0, 70.0);
        }
        let mut x = 15.0;
        while x < x1 {
            // Faster than the ego (10 m/s), so they pull away instead of being driven through.
            let speed = self.rng.range(11.0, 14.0);
            self.car(x, -1.75, 0.0, speed);
            x += self.rng.range(40.0, 90.0);
        }
        let mut x = x0 + self.rng.range(0.0, 10.0);
        while x < x1 {
            let side = if self.rng.chance(0.5) { 1.0 } else { -1.0 };
            let speed = if self.rng.chance(0.6) {
                self.rng.range(0.8, 1.6)
            } else {
                0.0
            };
            let heading = if self.rng.chance(0.5) { 0.0 } else { pi };
            let y = side * self.rng.range(ROAD_HALF + 0.6, SIDEWALK_OUT - 0.4);
            self.person(x, y, speed, heading);
            x += self.rng.range(6.0, 25.0);
        }
        let mut x = x0 + self.rng.range(10.0, 30.0);
        while x < x1 {
            let (y, yaw) = if self.rng.chance(0.5) { (-3.2, 0.0) } else { (3.2, pi) };
            let speed = self.rng.range(3.0, 6.0);
            self.cyclist(x, y, yaw, speed);
            x += self.rng.range(30.0, 80.0);
        }
    }
}

impl Scene {
    /// A street from `x0` to `x1` metres along +x, deterministic for `seed`.
    pub fn generate(seed: u64, x0: f32, x1: f32, classes: &ClassTable) -> Scene {
        let mut b = Builder {
            classes,
            rng: Rng::new(seed, 1),
            scene: Scene {
                stuff: Vec::new(),
                thing_parts: Vec::new(),
                things: Vec::new(),
            },
            next_instance: 0,
        };
        b.ground(x0, x1);
        b.buildings(x0, x1);
        b.street_furniture(x0, x1);
        b.traffic(x0, x1);
        b.scene
    }

    /// The primitives at time `t` seconds (moving things advanced along their heading).
    pub fn at(&self, t: f32) -> (Vec<Primitive>, Vec<Box3>) {
        let mut prims = self.stuff.clone();
        let mut boxes = Vec::with_capacity(self.things.len());
        for thing in &self.things {
            let (s, k) = thing.bbox.yaw.sin_cos();
            let d = thing.speed * t;
            let (dx, dy) = (d * k, d * s);
            let dz = SLOPE * dx;
            let mut bbox = thing.bbox;
            bbox.center = [bbox.center[0] + dx, bbox.center[1] + dy, bbox.center[2] + dz];
            boxes.push(bbox);
            for part in &self.thing_parts[thing.parts.0..thing.parts.0 + thing.parts.1] {
                let shape = match part.shape {
                    Shape::Box { c, h, yaw } => Shape::Box {
                        c: [c[0] + dx, c[1] + dy, c[2] + dz],
                        h,
                        yaw,
                    },
                    Shape::Cylinder { c, r, z0, z1 } => Shape::Cylinder {
                        c: [c[0] + dx, c[1] + dy],
                        r,
                        z0: z0 + dz,
                        z1: z1 + dz,
                    },
                    Shape::Sphere { c, r } => Shape::Sphere {
                        c: [c[0] + dx, c[1] + dy, c[2] + dz],
                        r,
                    },
                    plane @ Shape::Plane { .. } => plane,
                };
                prims.push(Primitive { shape, ..*part });
            }
        }
        (prims, boxes)
    }
}
