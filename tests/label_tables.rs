//! Every entry of each built-in label table against the mapping its dataset publishes,
//! written out here as the published file gives it (id, name, learning class, colour as RGB;
//! the YAML files give colours as BGR). A table that drifts from its source fails by id.

use lidar_ood::manifest::{LabelTable, Manifest};

/// semantic-kitti-api `config/semantic-kitti.yaml` (PRBonn/semantic-kitti-api): labels,
/// learning_map, color_map.
const SEMANTIC_KITTI: &[(u16, &str, usize, [u8; 3])] = &[
    (0, "unlabeled", 0, [0, 0, 0]),
    (1, "outlier", 0, [255, 0, 0]),
    (10, "car", 1, [100, 150, 245]),
    (11, "bicycle", 2, [100, 230, 245]),
    (13, "bus", 5, [100, 80, 250]),
    (15, "motorcycle", 3, [30, 60, 150]),
    (16, "on-rails", 5, [0, 0, 255]),
    (18, "truck", 4, [80, 30, 180]),
    (20, "other-vehicle", 5, [0, 0, 255]),
    (30, "person", 6, [255, 30, 30]),
    (31, "bicyclist", 7, [255, 40, 200]),
    (32, "motorcyclist", 8, [150, 30, 90]),
    (40, "road", 9, [255, 0, 255]),
    (44, "parking", 10, [255, 150, 255]),
    (48, "sidewalk", 11, [75, 0, 75]),
    (49, "other-ground", 12, [175, 0, 75]),
    (50, "building", 13, [255, 200, 0]),
    (51, "fence", 14, [255, 120, 50]),
    (52, "other-structure", 0, [255, 150, 0]),
    (60, "lane-marking", 9, [150, 255, 170]),
    (70, "vegetation", 15, [0, 175, 0]),
    (71, "trunk", 16, [135, 60, 0]),
    (72, "terrain", 17, [150, 240, 80]),
    (80, "pole", 18, [255, 240, 150]),
    (81, "traffic-sign", 19, [255, 0, 0]),
    (99, "other-object", 0, [50, 255, 255]),
    (252, "moving-car", 1, [100, 150, 245]),
    (253, "moving-bicyclist", 7, [255, 40, 200]),
    (254, "moving-person", 6, [255, 30, 30]),
    (255, "moving-motorcyclist", 8, [150, 30, 90]),
    (256, "moving-on-rails", 5, [0, 0, 255]),
    (257, "moving-bus", 5, [100, 80, 250]),
    (258, "moving-truck", 4, [80, 30, 180]),
    (259, "moving-other-vehicle", 5, [0, 0, 255]),
];

/// The learning classes of semantic-kitti.yaml (`labels[learning_map_inv[k]]`; 0 = unlabeled).
const SEMANTIC_KITTI_LEARNING: &[&str] = &[
    "unlabeled",
    "car",
    "bicycle",
    "motorcycle",
    "truck",
    "other-vehicle",
    "person",
    "bicyclist",
    "motorcyclist",
    "road",
    "parking",
    "sidewalk",
    "other-ground",
    "building",
    "fence",
    "vegetation",
    "trunk",
    "terrain",
    "pole",
    "traffic-sign",
];

/// SemanticPOSS `semantic-poss.yaml` (as shipped by the POSS devkit and by the LIDO code,
/// SiMoM0/LIDO `config/labels/semantic-poss.yaml`): labels, learning_map, color_map.
const SEMANTIC_POSS: &[(u16, &str, usize, [u8; 3])] = &[
    (0, "unlabeled", 0, [0, 0, 0]),
    (1, "not know", 0, [0, 0, 0]),
    (4, "1 person", 1, [255, 30, 30]),
    (5, "2+ person", 1, [255, 30, 30]),
    (6, "rider", 2, [255, 40, 200]),
    (7, "car", 3, [100, 150, 245]),
    (8, "trunk", 4, [135, 60, 0]),
    (9, "plants", 5, [0, 175, 0]),
    (10, "traffic sign 1", 6, [255, 0, 0]),
    (11, "traffic sign 2", 6, [255, 0, 0]),
    (12, "traffic sign 3", 6, [255, 0, 0]),
    (13, "pole", 7, [255, 240, 150]),
    (14, "trashcan", 8, [125, 255, 0]),
    (15, "building", 9, [255, 200, 0]),
    (16, "cone/stone", 10, [50, 255, 255]),
    (17, "fence", 11, [255, 120, 50]),
    (18, "not know", 0, [0, 0, 0]),
    (19, "not know", 0, [0, 0, 0]),
    (20, "not know", 0, [0, 0, 0]),
    (21, "bike", 12, [100, 230, 245]),
    (22, "ground", 13, [128, 128, 128]),
];

/// nuScenes lidarseg ids as nuscenes2kitti writes them, with LIDO's learning map
/// (SiMoM0/LIDO `config/labels/nuscenes.yaml`). Its colour map is a copy of POSS's, not
/// nuScenes', so colours are not compared (ours are nuscenes-devkit's).
const NUSCENES: &[(u16, &str, usize)] = &[
    (0, "noise", 0),
    (1, "animal", 0),
    (2, "human.pedestrian.adult", 7),
    (3, "human.pedestrian.child", 7),
    (4, "human.pedestrian.construction_worker", 7),
    (5, "human.pedestrian.personal_mobility", 0),
    (6, "human.pedestrian.police_officer", 7),
    (7, "human.pedestrian.stroller", 0),
    (8, "human.pedestrian.wheelchair", 0),
    (9, "movable_object.barrier", 1),
    (10, "movable_object.debris", 0),
    (11, "movable_object.pushable_pullable", 0),
    (12, "movable_object.trafficcone", 8),
    (13, "static_object.bicycle_rack", 0),
    (14, "vehicle.bicycle", 2),
    (15, "vehicle.bus.bendy", 3),
    (16, "vehicle.bus.rigid", 3),
    (17, "vehicle.car", 4),
    (18, "vehicle.construction", 5),
    (19, "vehicle.emergency.ambulance", 0),
    (20, "vehicle.emergency.police", 0),
    (21, "vehicle.motorcycle", 6),
    (22, "vehicle.trailer", 9),
    (23, "vehicle.truck", 10),
    (24, "flat.driveable_surface", 11),
    (25, "flat.other", 12),
    (26, "flat.sidewalk", 13),
    (27, "flat.terrain", 14),
    (28, "static.manmade", 15),
    (29, "static.other", 0),
    (30, "static.vegetation", 16),
    (31, "vehicle.ego", 0),
];

fn table(manifest: &str) -> (LabelTable, u16) {
    let m = Manifest::load(manifest).unwrap();
    (m.labels.clone(), m.file.anomaly_label)
}

/// The table holds exactly the published ids plus the anomaly label (learning class 0).
fn check_ids(t: &LabelTable, anomaly: u16, published: &[(u16, &str, usize)], what: &str) {
    for &(id, name, learning) in published {
        let e = t
            .labels
            .iter()
            .find(|l| l.id == id)
            .unwrap_or_else(|| panic!("{what}: id {id} ({name}) missing from the table"));
        assert_eq!(e.name, name, "{what}: name of id {id}");
        assert_eq!(
            e.learning, learning,
            "{what}: learning class of id {id} ({name})"
        );
    }
    for l in &t.labels {
        assert!(
            l.id == anomaly || published.iter().any(|p| p.0 == l.id),
            "{what}: id {} ({}) is not in the published table",
            l.id,
            l.name
        );
    }
    let a = t
        .labels
        .iter()
        .find(|l| l.id == anomaly)
        .expect("anomaly label listed");
    assert_eq!(
        a.learning, 0,
        "{what}: the anomaly label maps to the ignored class"
    );
    assert_eq!(t.labels.len(), published.len() + 1, "{what}: duplicate ids");
}

fn check_colors(t: &LabelTable, published: &[(u16, &str, usize, [u8; 3])], what: &str) {
    for &(id, name, _, rgb) in published {
        assert_eq!(t.color(id), rgb, "{what}: colour of id {id} ({name})");
    }
}

fn without_color(p: &[(u16, &'static str, usize, [u8; 3])]) -> Vec<(u16, &'static str, usize)> {
    p.iter().map(|&(i, n, l, _)| (i, n, l)).collect()
}

#[test]
fn semantickitti_table_is_semantic_kitti_yaml() {
    let (t, anomaly) = table("semantickitti-ood");
    assert_eq!(anomaly, 2);
    check_ids(&t, anomaly, &without_color(SEMANTIC_KITTI), "SemanticKITTI");
    check_colors(&t, SEMANTIC_KITTI, "SemanticKITTI");
    assert_eq!(t.learning_classes, SEMANTIC_KITTI_LEARNING);
}

#[test]
fn semanticposs_table_is_semantic_poss_yaml() {
    let (t, anomaly) = table("semanticposs-ood");
    assert_eq!(anomaly, 2);
    check_ids(&t, anomaly, &without_color(SEMANTIC_POSS), "SemanticPOSS");
    check_colors(&t, SEMANTIC_POSS, "SemanticPOSS");
    // 14 learning classes (learning_map_inv has 0..13).
    assert_eq!(t.learning_classes.len(), 14);
    // The three traffic signs are one class; pole, trashcan, building, cone/stone, fence follow.
    for (id, class) in [
        (10, "traffic-sign"),
        (11, "traffic-sign"),
        (12, "traffic-sign"),
        (13, "pole"),
        (14, "trashcan"),
        (15, "building"),
        (16, "cone/stone"),
        (17, "fence"),
        (21, "bike"),
        (22, "ground"),
    ] {
        assert_eq!(t.learning_classes[t.learning(id)], class, "POSS id {id}");
    }
}

#[test]
fn nuscenes_table_is_lidos_nuscenes_yaml() {
    let (t, anomaly) = table("nuscenes-ood");
    assert_eq!(anomaly, 100);
    check_ids(&t, anomaly, NUSCENES, "nuScenes");
    assert_eq!(t.learning_classes.len(), 17);
}

/// The "real objects" `audit --base` compares inserted objects with are each dataset's
/// published panoptic things, as the source line gives them.
#[test]
fn real_object_classes_are_the_published_panoptic_things() {
    // semantic-kitti-api evaluate_panoptic.py (PRBonn/semantic-kitti-api @ a9c749e, line 218).
    let kitti = "things = ['car', 'truck', 'bicycle', 'motorcycle', 'other-vehicle', 'person', \
                 'bicyclist', 'motorcyclist']";
    // nuscenes-devkit python-sdk/nuscenes/eval/panoptic/utils.py (nutonomy/nuscenes-devkit @
    // d9de17a), PanopticClassMapper.get_things.
    let nuscenes = "thing_names = {'barrier', 'bicycle', 'bus', 'car', 'construction_vehicle', \
                    'motorcycle', 'pedestrian', 'traffic_cone', 'trailer', 'truck'}";
    let quoted = |line: &str| -> Vec<String> {
        line.split('\'')
            .skip(1)
            .step_by(2)
            .map(str::to_string)
            .collect()
    };
    for (labels, published) in [
        ("labels-semantickitti.toml", kitti),
        ("labels-nuscenes.toml", nuscenes),
    ] {
        let ours = lidar_ood::real_objects::real_object_classes(labels).unwrap();
        assert_eq!(ours, quoted(published), "{labels}");
        let table: LabelTable =
            toml::from_str(lidar_ood::manifest::builtin(labels).unwrap()).unwrap();
        lidar_ood::real_objects::real_object_labels(&table, &ours).unwrap();
    }
}
