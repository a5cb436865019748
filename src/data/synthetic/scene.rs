//! Scene geometry and ray casting: analytic primitives (ground plane, yaw-oriented boxes,
//! vertical cylinders, spheres, an inward-facing room box) over a uniform 2D grid.
//!
//! Why not parry3d: parry3d 0.31 is built on glam, so every query would convert from nalgebra,
//! and the worlds here are a few analytic primitive kinds whose exact slab and quadric tests,
//! walked along a ground-plane grid (rays of a street scene are nearly horizontal), are short,
//! exact and need no meshes or BVH build.

use super::texture::Material;

/// A 3D vector in f32 (render math stays in f32 for speed).
pub type V3 = [f32; 3];

#[inline]
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Geometric shapes.
#[derive(Debug, Clone, Copy)]
pub enum Shape {
    /// A box with centre `c`, half extents `h` (local x, y, z) and rotation `yaw` about z.
    Box {
        /// Centre.
        c: V3,
        /// Half extents in the box frame.
        h: V3,
        /// cos(yaw).
        cos_yaw: f32,
        /// sin(yaw).
        sin_yaw: f32,
    },
    /// A vertical cylinder of radius `r` from `z0` to `z1` around `(x, y)`.
    Cylinder {
        /// Axis x.
        x: f32,
        /// Axis y.
        y: f32,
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
        c: V3,
        /// Radius.
        r: f32,
    },
}

/// A shape with its material.
#[derive(Debug, Clone)]
pub struct Primitive {
    /// Geometry.
    pub shape: Shape,
    /// Surface appearance.
    pub material: Material,
}

/// A ray hit.
#[derive(Debug, Clone, Copy)]
pub struct Hit {
    /// Ray parameter (distance along a unit direction).
    pub t: f32,
    /// Unit surface normal (world).
    pub normal: V3,
    /// Surface coordinates `(u, v)` in metres (face-local horizontal, height).
    pub uv: [f32; 2],
    /// Index of the primitive, or `u32::MAX` for the ground plane.
    pub primitive: u32,
}

/// Marker for the ground plane in [`Hit::primitive`].
pub const GROUND: u32 = u32::MAX;

impl Shape {
    /// Axis-aligned xy bounds `[min_x, min_y, max_x, max_y]` and top height.
    pub fn bounds_xy(&self) -> ([f32; 4], f32) {
        match *self {
            Shape::Box {
                c,
                h,
                cos_yaw,
                sin_yaw,
            } => {
                let ex = (h[0] * cos_yaw).abs() + (h[1] * sin_yaw).abs();
                let ey = (h[0] * sin_yaw).abs() + (h[1] * cos_yaw).abs();
                ([c[0] - ex, c[1] - ey, c[0] + ex, c[1] + ey], c[2] + h[2])
            }
            Shape::Cylinder { x, y, r, z1, .. } => ([x - r, y - r, x + r, y + r], z1),
            Shape::Sphere { c, r } => ([c[0] - r, c[1] - r, c[0] + r, c[1] + r], c[2] + r),
        }
    }

    /// Nearest hit with `t_min < t < t_max`.
    #[inline]
    pub fn intersect(&self, o: V3, d: V3, t_max: f32) -> Option<(f32, V3, [f32; 2])> {
        match *self {
            Shape::Box {
                c,
                h,
                cos_yaw,
                sin_yaw,
            } => hit_box(o, d, t_max, c, h, [cos_yaw, sin_yaw]),
            Shape::Cylinder { x, y, r, z0, z1 } => hit_cylinder(o, d, t_max, [x, y], r, [z0, z1]),
            Shape::Sphere { c, r } => hit_sphere(o, d, t_max, c, r),
        }
    }
}

/// Hits closer than this are the surface the ray starts on.
const T_MIN: f32 = 1e-3;

/// A ray against a box centred at `c` with half-extents `h`, turned by the yaw whose cosine and
/// sine are `yaw`: distance, world normal and face coordinates.
#[inline]
fn hit_box(o: V3, d: V3, t_max: f32, c: V3, h: V3, yaw: [f32; 2]) -> Option<(f32, V3, [f32; 2])> {
    let [cos_yaw, sin_yaw] = yaw;
    // Into the box frame: rotate by -yaw about z.
    let rel = sub(o, c);
    let lo = [
        cos_yaw * rel[0] + sin_yaw * rel[1],
        -sin_yaw * rel[0] + cos_yaw * rel[1],
        rel[2],
    ];
    let ld = [
        cos_yaw * d[0] + sin_yaw * d[1],
        -sin_yaw * d[0] + cos_yaw * d[1],
        d[2],
    ];
    let mut t0 = T_MIN;
    let mut t1 = t_max;
    let mut axis = 0usize;
    let mut sign = 1.0f32;
    for k in 0..3 {
        let inv = 1.0 / ld[k];
        let mut ta = (-h[k] - lo[k]) * inv;
        let mut tb = (h[k] - lo[k]) * inv;
        let mut s = -1.0;
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
            s = 1.0;
        }
        if ta > t0 {
            t0 = ta;
            axis = k;
            sign = s;
        }
        t1 = t1.min(tb);
        if t0 > t1 {
            return None;
        }
    }
    if t0 <= T_MIN {
        return None; // origin inside the box
    }
    let mut ln = [0.0f32; 3];
    ln[axis] = sign;
    let normal = [
        cos_yaw * ln[0] - sin_yaw * ln[1],
        sin_yaw * ln[0] + cos_yaw * ln[1],
        ln[2],
    ];
    let p = [lo[0] + t0 * ld[0], lo[1] + t0 * ld[1], lo[2] + t0 * ld[2]];
    let uv = match axis {
        0 => [p[1] + h[1], p[2] + h[2]],
        1 => [p[0] + h[0], p[2] + h[2]],
        _ => [p[0] + h[0], p[1] + h[1]],
    };
    Some((t0, normal, uv))
}

/// A ray against a vertical cylinder at `xy` of radius `r` from `z[0]` to `z[1]`.
#[inline]
fn hit_cylinder(
    o: V3,
    d: V3,
    t_max: f32,
    xy: [f32; 2],
    r: f32,
    z: [f32; 2],
) -> Option<(f32, V3, [f32; 2])> {
    let ([x, y], [z0, z1]) = (xy, z);
    let (ox, oy) = (o[0] - x, o[1] - y);
    let a = d[0] * d[0] + d[1] * d[1];
    if a < 1e-12 {
        return None;
    }
    let b = ox * d[0] + oy * d[1];
    let cc = ox * ox + oy * oy - r * r;
    let disc = b * b - a * cc;
    if disc < 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / a;
    if t <= T_MIN || t >= t_max {
        return None;
    }
    let hz = o[2] + t * d[2];
    if hz < z0 || hz > z1 {
        return None;
    }
    let (px, py) = (ox + t * d[0], oy + t * d[1]);
    let normal = [px / r, py / r, 0.0];
    Some((t, normal, [py.atan2(px) * r, hz - z0]))
}

/// A ray against a sphere at `c` of radius `r`.
#[inline]
fn hit_sphere(o: V3, d: V3, t_max: f32, c: V3, r: f32) -> Option<(f32, V3, [f32; 2])> {
    let oc = sub(o, c);
    let b = dot(oc, d);
    let cc = dot(oc, oc) - r * r;
    let disc = b * b - cc;
    if disc < 0.0 {
        return None;
    }
    let t = -b - disc.sqrt();
    if t <= T_MIN || t >= t_max {
        return None;
    }
    let p = [oc[0] + t * d[0], oc[1] + t * d[1], oc[2] + t * d[2]];
    let normal = [p[0] / r, p[1] / r, p[2] / r];
    Some((t, normal, [p[1].atan2(p[0]) * r, p[2] + r]))
}

/// Uniform grid over the ground plane holding primitive indices per cell.
#[derive(Debug, Clone)]
struct Grid {
    origin: [f32; 2],
    cell_m: f32,
    nx: usize,
    ny: usize,
    /// Cell `c`'s primitives are `members[starts[c]..starts[c + 1]]`, in primitive order.
    starts: Vec<u32>,
    members: Vec<u32>,
}

impl Grid {
    /// The primitives overlapping cell `c`, in primitive order.
    fn cell(&self, c: usize) -> &[u32] {
        &self.members[self.starts[c] as usize..self.starts[c + 1] as usize]
    }
}

impl Grid {
    /// Where a ray from `o` along `d` enters the grid rectangle (in x and y), if it does
    /// before `t_max`.
    fn entry(&self, o: V3, d: V3, t_max: f32) -> Option<f32> {
        let (gx0, gy0) = (self.origin[0], self.origin[1]);
        let (gx1, gy1) = (
            gx0 + self.nx as f32 * self.cell_m,
            gy0 + self.ny as f32 * self.cell_m,
        );
        let mut t_enter = 0.0f32;
        let mut t_leave = t_max;
        for (o_k, d_k, lo, hi) in [(o[0], d[0], gx0, gx1), (o[1], d[1], gy0, gy1)] {
            if d_k.abs() < 1e-12 {
                if o_k < lo || o_k > hi {
                    return None;
                }
            } else {
                let (mut a, mut b) = ((lo - o_k) / d_k, (hi - o_k) / d_k);
                if a > b {
                    std::mem::swap(&mut a, &mut b);
                }
                t_enter = t_enter.max(a);
                t_leave = t_leave.min(b);
            }
        }
        (t_enter <= t_leave).then_some(t_enter)
    }
}

/// A renderable world: a textured ground plane (`z = 0`, optional), primitives, a sky.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Primitives.
    pub primitives: Vec<Primitive>,
    /// Ground plane material, when the world has one.
    pub ground: Option<Material>,
    /// Tallest primitive top, metres: rays above it going up hit nothing but sky.
    max_height_m: f32,
    grid: Grid,
}

impl Scene {
    /// Builds the scene and its grid (`cell_m` metres per cell).
    pub fn new(primitives: Vec<Primitive>, ground: Option<Material>, cell_m: f32) -> Self {
        let mut min = [f32::INFINITY; 2];
        let mut max = [f32::NEG_INFINITY; 2];
        let mut max_height_m = 0.0f32;
        for p in &primitives {
            let (b, top) = p.shape.bounds_xy();
            min[0] = min[0].min(b[0]);
            min[1] = min[1].min(b[1]);
            max[0] = max[0].max(b[2]);
            max[1] = max[1].max(b[3]);
            max_height_m = max_height_m.max(top);
        }
        if primitives.is_empty() {
            min = [0.0, 0.0];
            max = [1.0, 1.0];
        }
        let nx = (((max[0] - min[0]) / cell_m).ceil() as usize).max(1);
        let ny = (((max[1] - min[1]) / cell_m).ceil() as usize).max(1);
        // Each primitive's cell rectangle, then the cells' lists in one array (compressed rows:
        // a cell's primitives in primitive order, an empty cell costs one offset).
        let rects: Vec<[usize; 4]> = primitives
            .iter()
            .map(|p| {
                let (b, _) = p.shape.bounds_xy();
                [
                    (((b[0] - min[0]) / cell_m).floor() as usize).min(nx - 1),
                    (((b[1] - min[1]) / cell_m).floor() as usize).min(ny - 1),
                    (((b[2] - min[0]) / cell_m).floor() as usize).min(nx - 1),
                    (((b[3] - min[1]) / cell_m).floor() as usize).min(ny - 1),
                ]
            })
            .collect();
        let mut starts = vec![0u32; nx * ny + 1];
        for &[cx0, cy0, cx1, cy1] in &rects {
            for cy in cy0..=cy1 {
                for cx in cx0..=cx1 {
                    starts[cy * nx + cx + 1] += 1;
                }
            }
        }
        for c in 0..nx * ny {
            starts[c + 1] += starts[c];
        }
        let mut fill: Vec<u32> = starts[..nx * ny].to_vec();
        let mut members = vec![0u32; starts[nx * ny] as usize];
        for (i, &[cx0, cy0, cx1, cy1]) in rects.iter().enumerate() {
            for cy in cy0..=cy1 {
                for cx in cx0..=cx1 {
                    let slot = &mut fill[cy * nx + cx];
                    members[*slot as usize] = i as u32;
                    *slot += 1;
                }
            }
        }
        Self {
            primitives,
            ground,
            max_height_m,
            grid: Grid {
                origin: min,
                cell_m,
                nx,
                ny,
                starts,
                members,
            },
        }
    }

    /// Nearest hit along the unit direction `d` from `o`, up to `t_max` metres.
    pub fn cast(&self, o: V3, d: V3, t_max: f32) -> Option<Hit> {
        let mut best = self.ground_hit(o, d, t_max);
        let mut t_best = best.as_ref().map_or(t_max, |h| h.t);
        // Rays that climb above every primitive can stop there.
        if d[2] > 1e-6 {
            let t_top = (self.max_height_m - o[2]) / d[2];
            if t_top < t_best {
                t_best = t_top.max(0.0);
            }
        }
        let g = &self.grid;
        let test_cell = |cell: usize, t_best: &mut f32, best: &mut Option<Hit>| {
            for &pi in g.cell(cell) {
                let prim = &self.primitives[pi as usize];
                if let Some((t, normal, uv)) = prim.shape.intersect(o, d, *t_best) {
                    *t_best = t;
                    *best = Some(Hit {
                        t,
                        normal,
                        uv,
                        primitive: pi,
                    });
                }
            }
        };
        // 2D DDA over the grid (Amanatides & Woo), clipped to the grid rectangle.
        let (gx0, gy0) = (g.origin[0], g.origin[1]);
        let Some(t_enter) = g.entry(o, d, t_best) else {
            return best;
        };
        let start = [
            o[0] + d[0] * (t_enter + 1e-4),
            o[1] + d[1] * (t_enter + 1e-4),
        ];
        let mut cx = (((start[0] - gx0) / g.cell_m).floor() as isize).clamp(0, g.nx as isize - 1);
        let mut cy = (((start[1] - gy0) / g.cell_m).floor() as isize).clamp(0, g.ny as isize - 1);
        let step_x: isize = if d[0] >= 0.0 { 1 } else { -1 };
        let step_y: isize = if d[1] >= 0.0 { 1 } else { -1 };
        let next_boundary = |c: isize, step: isize, origin: f32| {
            origin + (c + (step > 0) as isize) as f32 * g.cell_m
        };
        let mut t_next_x = if d[0].abs() < 1e-12 {
            f32::INFINITY
        } else {
            (next_boundary(cx, step_x, gx0) - o[0]) / d[0]
        };
        let mut t_next_y = if d[1].abs() < 1e-12 {
            f32::INFINITY
        } else {
            (next_boundary(cy, step_y, gy0) - o[1]) / d[1]
        };
        let dt_x = if d[0].abs() < 1e-12 {
            f32::INFINITY
        } else {
            g.cell_m / d[0].abs()
        };
        let dt_y = if d[1].abs() < 1e-12 {
            f32::INFINITY
        } else {
            g.cell_m / d[1].abs()
        };
        loop {
            test_cell(cy as usize * g.nx + cx as usize, &mut t_best, &mut best);
            let t_cell_exit = t_next_x.min(t_next_y);
            if t_cell_exit >= t_best {
                break;
            }
            if t_next_x < t_next_y {
                cx += step_x;
                t_next_x += dt_x;
            } else {
                cy += step_y;
                t_next_y += dt_y;
            }
            if cx < 0 || cy < 0 || cx >= g.nx as isize || cy >= g.ny as isize {
                break;
            }
        }
        best
    }

    /// The ground plane's hit, if the ray goes down onto it before `t_max`.
    fn ground_hit(&self, o: V3, d: V3, t_max: f32) -> Option<Hit> {
        if self.ground.is_none() || d[2] >= -1e-6 || o[2] <= 0.0 {
            return None;
        }
        let t = -o[2] / d[2];
        (t < t_max).then(|| Hit {
            t,
            normal: [0.0, 0.0, 1.0],
            uv: [o[0] + t * d[0], o[1] + t * d[1]],
            primitive: GROUND,
        })
    }

    /// Material of a hit.
    pub fn material(&self, hit: &Hit) -> Option<&Material> {
        if hit.primitive == GROUND {
            self.ground.as_ref()
        } else {
            self.primitives
                .get(hit.primitive as usize)
                .map(|p| &p.material)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synthetic::texture::Material;

    fn prim(shape: Shape) -> Primitive {
        Primitive {
            shape,
            material: Material::Solid {
                rgb: [0.5, 0.5, 0.5],
            },
        }
    }

    #[test]
    fn rotated_box_cylinder_sphere_and_ground_hits() {
        let yaw = 0.5f32;
        let scene = Scene::new(
            vec![
                prim(Shape::Box {
                    c: [10.0, 0.0, 1.0],
                    h: [1.0, 1.0, 1.0],
                    cos_yaw: yaw.cos(),
                    sin_yaw: yaw.sin(),
                }),
                prim(Shape::Cylinder {
                    x: 0.0,
                    y: 10.0,
                    r: 0.5,
                    z0: 0.0,
                    z1: 3.0,
                }),
                prim(Shape::Sphere {
                    c: [-10.0, 0.0, 1.0],
                    r: 2.0,
                }),
            ],
            Some(Material::Solid {
                rgb: [0.2, 0.2, 0.2],
            }),
            4.0,
        );
        let o = [0.0, 0.0, 1.0];
        let h = scene.cast(o, [1.0, 0.0, 0.0], 100.0).unwrap();
        // The rotated box's near face along +x: distance from centre along x = 1/cos(0.5).
        assert!((h.t - (10.0 - 1.0 / yaw.cos())).abs() < 1e-3, "{}", h.t);
        assert_eq!(h.primitive, 0);
        let h = scene.cast(o, [0.0, 1.0, 0.0], 100.0).unwrap();
        assert!((h.t - 9.5).abs() < 1e-4);
        let h = scene.cast(o, [-1.0, 0.0, 0.0], 100.0).unwrap();
        assert!((h.t - 8.0).abs() < 1e-4);
        let s = std::f32::consts::FRAC_1_SQRT_2;
        let h = scene.cast(o, [0.0, -s, -s], 100.0).unwrap();
        assert_eq!(h.primitive, GROUND);
        assert!((h.t - std::f32::consts::SQRT_2).abs() < 1e-4);
        assert!(scene.cast(o, [0.0, 0.0, 1.0], 100.0).is_none(), "sky");
    }
}
