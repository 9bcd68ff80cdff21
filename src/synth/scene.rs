//! A seeded procedural street: sloped, cambered road with lane markings, raised sidewalks with
//! curbs, a parking strip, other-ground, terrain, buildings, fences, trees, poles, signs and
//! parked cars, all as triangles tagged with a material.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::geometry::Builder;

/// Scene materials; the sensor profile maps them to a dataset's label ids.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[repr(u8)]
pub enum Material {
    Road,
    LaneMarking,
    Sidewalk,
    Parking,
    OtherGround,
    Terrain,
    Building,
    Fence,
    Vegetation,
    Trunk,
    Pole,
    TrafficSign,
    Car,
}

pub const MATERIALS: [Material; 13] = [
    Material::Road,
    Material::LaneMarking,
    Material::Sidewalk,
    Material::Parking,
    Material::OtherGround,
    Material::Terrain,
    Material::Building,
    Material::Fence,
    Material::Vegetation,
    Material::Trunk,
    Material::Pole,
    Material::TrafficSign,
    Material::Car,
];

impl Material {
    pub fn key(self) -> &'static str {
        match self {
            Material::Road => "road",
            Material::LaneMarking => "lane_marking",
            Material::Sidewalk => "sidewalk",
            Material::Parking => "parking",
            Material::OtherGround => "other_ground",
            Material::Terrain => "terrain",
            Material::Building => "building",
            Material::Fence => "fence",
            Material::Vegetation => "vegetation",
            Material::Trunk => "trunk",
            Material::Pole => "pole",
            Material::TrafficSign => "traffic_sign",
            Material::Car => "car",
        }
    }

    /// Diffuse reflectivity used for the synthetic intensity.
    pub fn reflectivity(self) -> f64 {
        match self {
            Material::Road | Material::Parking => 0.25,
            Material::LaneMarking => 0.8,
            Material::Sidewalk | Material::OtherGround => 0.35,
            Material::Terrain => 0.3,
            Material::Building => 0.4,
            Material::Fence => 0.45,
            Material::Vegetation => 0.5,
            Material::Trunk => 0.3,
            Material::Pole => 0.45,
            Material::TrafficSign => 0.95,
            Material::Car => 0.3,
        }
    }

    fn tag(self) -> u8 {
        self as u8
    }

    pub fn from_tag(t: u8) -> Material {
        MATERIALS[t as usize]
    }
}

/// The scene with the instance id of each polygon (cars get one each; 0 = stuff).
pub struct Scene {
    pub geometry: Builder,
    pub instances: Vec<u16>,
    pub sensor_height: f64,
}

/// Road surface height: slope along x, camber across y, sensor at z = 0 above the road.
struct Ground {
    slope: f64,
    camber: f64,
    base: f64,
}

impl Ground {
    fn z(&self, x: f64, y: f64) -> f64 {
        self.base + self.slope * x - self.camber * y.abs()
    }
}

/// Tessellated ground strip x in [x0, x1], y in [y0, y1], lifted by `lift` above the road law.
fn strip(b: &mut Builder, g: &Ground, x: [f64; 2], y: [f64; 2], lift: f64, step: f64, m: Material) {
    let nx = ((x[1] - x[0]) / step).ceil().max(1.0) as usize;
    let ny = ((y[1] - y[0]) / 1.0).ceil().max(1.0) as usize;
    for i in 0..nx {
        for j in 0..ny {
            let (xa, xb) = (
                x[0] + (x[1] - x[0]) * i as f64 / nx as f64,
                x[0] + (x[1] - x[0]) * (i + 1) as f64 / nx as f64,
            );
            let (ya, yb) = (
                y[0] + (y[1] - y[0]) * j as f64 / ny as f64,
                y[0] + (y[1] - y[0]) * (j + 1) as f64 / ny as f64,
            );
            let p = |x: f64, y: f64| [x, y, g.z(x, y) + lift];
            b.quad(p(xa, ya), p(xb, ya), p(xb, yb), p(xa, yb), m.tag());
        }
    }
}

pub fn street(rng: &mut ChaCha8Rng, sensor_height: f64) -> Scene {
    let mut b = Builder::default();
    let mut instances_of_face: Vec<(usize, u16)> = Vec::new();
    let g = Ground {
        slope: rng.random_range(-0.03..0.03),
        camber: rng.random_range(0.01..0.025),
        base: -sensor_height,
    };
    let half = rng.random_range(3.2..4.2); // half road width
    let (x0, x1) = (-90.0, 90.0);
    let curb = 0.15;
    // Road and dashed centre line.
    strip(
        &mut b,
        &g,
        [x0, x1],
        [-half, half],
        0.0,
        2.0,
        Material::Road,
    );
    let mut x = x0;
    while x < x1 {
        strip(
            &mut b,
            &g,
            [x, x + 3.0],
            [-0.08, 0.08],
            0.01,
            3.0,
            Material::LaneMarking,
        );
        x += 6.0;
    }
    // Left: parking strip at road level, then a curb and the sidewalk.
    let park = (rng.random_range(-40.0..-10.0), rng.random_range(10.0..40.0));
    strip(
        &mut b,
        &g,
        [park.0, park.1],
        [half, half + 2.5],
        0.0,
        2.0,
        Material::Parking,
    );
    strip(
        &mut b,
        &g,
        [x0, park.0],
        [half, half + 2.5],
        curb,
        2.0,
        Material::Sidewalk,
    );
    strip(
        &mut b,
        &g,
        [park.1, x1],
        [half, half + 2.5],
        curb,
        2.0,
        Material::Sidewalk,
    );
    let sw_l = half + 2.5 + rng.random_range(2.0..3.5);
    strip(
        &mut b,
        &g,
        [x0, x1],
        [half + 2.5, sw_l],
        curb,
        2.0,
        Material::Sidewalk,
    );
    // Right: curb face and sidewalk, then other-ground.
    let sw_r = -(half + rng.random_range(2.5..4.0));
    let curb_face = |b: &mut Builder, y: f64, xa: f64, xb: f64| {
        let p = |x: f64, lift: f64| [x, y, g.z(x, y) + lift];
        b.quad(
            p(xa, 0.0),
            p(xb, 0.0),
            p(xb, curb),
            p(xa, curb),
            Material::Sidewalk.tag(),
        );
    };
    curb_face(&mut b, -half, x0, x1);
    curb_face(&mut b, half, x0, park.0);
    curb_face(&mut b, half, park.1, x1);
    strip(
        &mut b,
        &g,
        [x0, x1],
        [sw_r, -half],
        curb,
        2.0,
        Material::Sidewalk,
    );
    let og = sw_r - rng.random_range(1.5..3.0);
    strip(
        &mut b,
        &g,
        [x0, x1],
        [og, sw_r],
        curb,
        3.0,
        Material::OtherGround,
    );
    // Terrain beyond, out to the scene edge.
    strip(
        &mut b,
        &g,
        [x0, x1],
        [-90.0, og],
        curb,
        6.0,
        Material::Terrain,
    );
    strip(
        &mut b,
        &g,
        [x0, x1],
        [sw_l, 90.0],
        curb,
        6.0,
        Material::Terrain,
    );
    // Buildings on the left in blocks with gaps; a fence on the right.
    let mut x = x0;
    while x < x1 {
        let w = rng.random_range(8.0..20.0);
        if rng.random::<f64>() < 0.75 {
            let y = sw_l + rng.random_range(1.0..6.0);
            let z = g.z(x, y) + curb;
            b.cuboid(
                [x, y, z],
                [
                    x + w,
                    y + rng.random_range(6.0..15.0),
                    z + rng.random_range(5.0..15.0),
                ],
                Material::Building.tag(),
            );
        }
        x += w + rng.random_range(2.0..8.0);
    }
    let fy = og - rng.random_range(4.0..10.0);
    let mut x = x0;
    while x < x1 {
        let len = rng.random_range(10.0..30.0);
        let z = g.z(x, fy) + curb;
        b.quad(
            [x, fy, z],
            [x + len, fy, z],
            [x + len, fy, z + 1.5],
            [x, fy, z + 1.5],
            Material::Fence.tag(),
        );
        x += len + rng.random_range(3.0..15.0);
    }
    // Trees on the terrain strips and poles with signs on the sidewalks.
    for _ in 0..rng.random_range(10..25) {
        let side = rng.random::<bool>();
        let x = rng.random_range(x0..x1);
        let y = if side {
            rng.random_range(og - 3.0..og - 0.5)
        } else {
            rng.random_range(sw_l + 0.3..sw_l + 1.0)
        };
        let z = g.z(x, y) + curb;
        let h = rng.random_range(2.0..4.0);
        b.lathe(
            x,
            y,
            &[(0.0, z), (0.15, z), (0.15, z + h), (0.0, z + h)],
            8,
            Material::Trunk.tag(),
        );
        let r = rng.random_range(1.2..2.5);
        b.lathe(
            x,
            y,
            &[
                (0.0, z + h - 0.3),
                (r, z + h + 0.4 * r),
                (r * 0.8, z + h + 1.4 * r),
                (0.0, z + h + 1.8 * r),
            ],
            10,
            Material::Vegetation.tag(),
        );
    }
    for _ in 0..rng.random_range(4..10) {
        let x = rng.random_range(x0..x1);
        let y = if rng.random::<bool>() {
            -half - 0.4
        } else {
            half + 2.5 + 0.4
        };
        let z = g.z(x, y) + curb;
        b.lathe(
            x,
            y,
            &[(0.0, z), (0.06, z), (0.06, z + 3.5), (0.0, z + 3.5)],
            6,
            Material::Pole.tag(),
        );
        if rng.random::<f64>() < 0.6 {
            b.quad(
                [x - 0.35, y, z + 2.6],
                [x + 0.35, y, z + 2.6],
                [x + 0.35, y, z + 3.3],
                [x - 0.35, y, z + 3.3],
                Material::TrafficSign.tag(),
            );
        }
    }
    // Parked cars on the parking strip and along the right curb, one instance each.
    let mut inst = 1u16;
    let mut add_car = |b: &mut Builder, x: f64, y: f64, yaw: f64| {
        let first = b.faces.len();
        let z = g.z(x, y);
        b.oriented_box(x, y, z + 0.25, [4.2, 1.8, 0.8], yaw, Material::Car.tag());
        b.oriented_box(
            x - 0.3,
            y,
            z + 1.05,
            [2.2, 1.6, 0.55],
            yaw,
            Material::Car.tag(),
        );
        instances_of_face.push((first, inst));
        inst += 1;
    };
    let mut x = park.0 + 1.0;
    while x + 4.5 < park.1 {
        if rng.random::<f64>() < 0.6 {
            add_car(&mut b, x + 2.1, half + 1.25, rng.random_range(-0.05..0.05));
        }
        x += rng.random_range(5.0..8.0);
    }
    for _ in 0..rng.random_range(0..4) {
        let x = rng.random_range(8.0..70.0) * if rng.random::<bool>() { 1.0 } else { -1.0 };
        add_car(
            &mut b,
            x,
            -half + 1.1,
            std::f64::consts::PI + rng.random_range(-0.05..0.05),
        );
    }
    // Instance per face: faces from a car's first face until the next car's.
    let mut instances = vec![0u16; b.faces.len()];
    for (k, &(first, id)) in instances_of_face.iter().enumerate() {
        let end = instances_of_face
            .get(k + 1)
            .map_or(first + 12, |n| n.0.min(first + 12));
        for f in instances.iter_mut().take(end).skip(first) {
            *f = id;
        }
    }
    Scene {
        geometry: b,
        instances,
        sensor_height,
    }
}
