//! Readers of the BOP files: good fixtures and every failure path, on tiny
//! inline files in a temporary folder.

use super::test_support::TempDir;
use super::*;

const CAMERA: &str = r#"{"cx": 325.2611, "cy": 242.04899, "depth_scale": 1.0,
  "fx": 572.4114, "fy": 573.57043, "height": 480, "width": 640}"#;

const MODELS_INFO: &str = r#"{
  "1": {"diameter": 102.099, "min_x": -37.9343, "min_y": -38.7996, "min_z": -45.8845,
        "size_x": 75.8686, "size_y": 77.5992, "size_z": 91.769},
  "10": {"diameter": 164.628, "min_x": -75.0923, "min_y": -53.5375, "min_z": -34.6207,
         "size_x": 150.185, "size_y": 107.075, "size_z": 69.2414,
         "symmetries_discrete": [[-0.999964, -0.00333777, -0.0077452, 0.232611, 0.00321462,
           -0.999869, 0.0158593, 0.694388, -0.00779712, 0.0158338, 0.999844, -0.0792063,
           0, 0, 0, 1]]},
  "20": {"diameter": 50.0, "min_x": -10, "min_y": -10, "min_z": -25,
         "size_x": 20, "size_y": 20, "size_z": 50,
         "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}
}"#;

const SCENE_CAMERA: &str = r#"{
  "3": {"cam_K": [572.4114, 0.0, 325.2611, 0.0, 573.57043, 242.04899, 0.0, 0.0, 1.0], "depth_scale": 1.0},
  "61": {"cam_K": [572.4114, 0.0, 325.2611, 0.0, 573.57043, 242.04899, 0.0, 0.0, 1.0]}
}"#;

const SCENE_GT: &str = r#"{
  "3": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [1.5, -2.0, 900.0], "obj_id": 1},
        {"cam_R_m2c": [0, -1, 0, 1, 0, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 700], "obj_id": 10}],
  "61": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 800], "obj_id": 1}]
}"#;

const SCENE_GT_INFO: &str = r#"{
  "3": [{"bbox_obj": [388, 164, 34, 45], "bbox_visib": [401, 164, 20, 33], "px_count_all": 1127,
         "px_count_valid": 1105, "px_count_visib": 225, "visib_fract": 0.19964507542147295},
        {"bbox_obj": [1, 2, 3, 4], "bbox_visib": [-1, -1, -1, -1], "px_count_all": 10,
         "px_count_valid": 10, "px_count_visib": 0, "visib_fract": 0.0}],
  "61": [{"bbox_obj": [1, 2, 3, 4], "bbox_visib": [1, 2, 3, 4], "px_count_all": 12,
          "px_count_valid": 12, "px_count_visib": 12, "visib_fract": 1.0}]
}"#;

const TARGETS: &str = r#"[
  {"im_id": 3, "inst_count": 1, "obj_id": 1, "scene_id": 2},
  {"im_id": 3, "inst_count": 1, "obj_id": 10, "scene_id": 2},
  {"im_id": 61, "inst_count": 2, "obj_id": 1, "scene_id": 2}
]"#;

/// A complete tiny dataset: root with camera, targets, models_eval info, and
/// split `test` with scene 2.
fn dataset(dir: &TempDir) -> BopDataset {
    dir.write("camera.json", CAMERA);
    dir.write("test_targets_bop19.json", TARGETS);
    dir.write("models_eval/models_info.json", MODELS_INFO);
    dir.write("test/000002/scene_camera.json", SCENE_CAMERA);
    dir.write("test/000002/scene_gt.json", SCENE_GT);
    dir.write("test/000002/scene_gt_info.json", SCENE_GT_INFO);
    // Not a scene: wrong name length, and a plain file.
    std::fs::create_dir_all(dir.path().join("test/02")).unwrap();
    dir.write("test/000009", "not a folder");
    BopDataset::open(dir.path(), "test").unwrap()
}

/// The error text, with the file name checked.
fn err_text(e: DataError, file: &str) -> String {
    let s = e.to_string();
    assert!(
        e.path().ends_with(file),
        "{s}: error should name {file}, names {}",
        e.path().display()
    );
    s
}

#[test]
fn reads_a_complete_dataset() {
    let dir = TempDir::new("bop-ok");
    let ds = dataset(&dir);
    assert_eq!(ds.scene_ids(), &[2]);
    assert_eq!(ds.split(), "test");
    let cam = ds.camera().unwrap();
    assert_eq!((cam.width_px, cam.height_px), (640, 480));
    assert_eq!(cam.intrinsics.fx, 572.4114);
    assert_eq!(cam.depth_scale, Some(1.0));

    let info = ds.models_info(ModelSet::ModelsEval).unwrap();
    assert_eq!(info.keys().copied().collect::<Vec<_>>(), vec![1, 10, 20]);
    assert_eq!(info[&1].diameter_mm, 102.099);
    assert!(!info[&1].is_symmetric());
    assert_eq!(info[&10].symmetries_discrete.len(), 1);
    let s = discrete_symmetry_transform(&info[&10].symmetries_discrete[0]);
    assert_eq!(s.cam_r_obj.matrix()[(0, 1)], -0.00333777);
    assert_eq!(s.cam_t_obj.y, 0.694388);
    assert_eq!(info[&20].symmetries_continuous[0].axis, [0.0, 0.0, 1.0]);
    assert!((info[&1].bbox.max_mm.x - (-37.9343 + 75.8686)).abs() < 1e-12);

    let scene = ds.scene(2).unwrap();
    assert_eq!(scene.gt[&3].len(), 2);
    assert_eq!(scene.gt[&3][1].obj_id, 10);
    assert_eq!(scene.gt[&3][0].cam_t_m2c_mm, [1.5, -2.0, 900.0]);
    assert_eq!(scene.gt[&3][1].pose().cam_r_obj.matrix()[(0, 1)], -1.0);
    assert_eq!(scene.gt_info[&3][1].bbox_visib, [-1, -1, -1, -1]);
    assert_eq!(scene.gt_info[&3][0].px_count_visib, 225);
    assert_eq!(scene.camera[&61].depth_scale, None);

    let targets = ds.targets_bop19().unwrap();
    assert_eq!(targets.len(), 3);
    assert_eq!(
        targets[2],
        Target {
            scene_id: 2,
            im_id: 61,
            obj_id: 1,
            inst_count: 2
        }
    );
}

#[test]
fn paths_follow_the_bop_layout() {
    let dir = TempDir::new("bop-paths");
    let ds = dataset(&dir);
    let root = dir.path();
    assert_eq!(ds.rgb_path(2, 61), root.join("test/000002/rgb/000061.png"));
    assert_eq!(
        ds.model_path(ModelSet::Models, 5),
        root.join("models/obj_000005.ply")
    );
    assert_eq!(
        ds.model_path(ModelSet::ModelsEval, 12),
        root.join("models_eval/obj_000012.ply")
    );
    assert_eq!(
        ds.models_info_path(ModelSet::Models),
        root.join("models/models_info.json")
    );
    assert_eq!(ds.scene_gt_path(2), root.join("test/000002/scene_gt.json"));
}

#[test]
fn open_errors() {
    let dir = TempDir::new("bop-open");
    let e = BopDataset::open(dir.path(), "test").unwrap_err();
    assert!(matches!(e, DataError::Io { .. }));
    std::fs::create_dir_all(dir.path().join("test/12")).unwrap();
    let e = BopDataset::open(dir.path(), "test").unwrap_err();
    assert!(err_text(e, "test").contains("no scene folder"));
}

#[test]
fn missing_and_malformed_json() {
    let dir = TempDir::new("bop-json");
    let ds = dataset(&dir);
    std::fs::remove_file(ds.camera_path()).unwrap();
    let e = ds.camera().unwrap_err();
    assert!(matches!(e, DataError::Io { .. }));
    assert_eq!(e.path(), ds.camera_path().as_path());

    dir.write("camera.json", r#"{"fx": 1.0, "#);
    let s = err_text(ds.camera().unwrap_err(), "camera.json");
    assert!(s.contains("invalid JSON"), "{s}");
    // JSON has no NaN: Python's json.dump writes it, serde rejects it.
    dir.write("camera.json", &CAMERA.replace("325.2611", "NaN"));
    assert!(err_text(ds.camera().unwrap_err(), "camera.json").contains("invalid JSON"));
}

/// Writes `text` to `rel`, reads with `read`, and checks the message.
fn expect_err<T: std::fmt::Debug>(
    dir: &TempDir,
    rel: &str,
    text: &str,
    read: impl Fn(&Path) -> Result<T>,
    want: &str,
) {
    let p = dir.write(rel, text);
    let file = rel.rsplit('/').next().unwrap_or(rel);
    let s = err_text(read(&p).unwrap_err(), file);
    assert!(s.contains(want), "{s}\n  should contain: {want}");
}

#[test]
fn camera_errors() {
    let dir = TempDir::new("bop-camera");
    let rd = |p: &Path| CameraInfo::read(p);
    expect_err(
        &dir,
        "camera.json",
        &CAMERA.replace("\"fx\"", "\"fz\""),
        rd,
        "missing key \"fx\"",
    );
    expect_err(
        &dir,
        "camera.json",
        &CAMERA.replace("640", "-640"),
        rd,
        "key \"width\": expected an unsigned integer",
    );
    expect_err(
        &dir,
        "camera.json",
        &CAMERA.replace("572.4114", "\"572\""),
        rd,
        "key \"fx\": expected a number",
    );
    expect_err(
        &dir,
        "camera.json",
        &CAMERA.replace("572.4114", "-5"),
        rd,
        "intrinsics: invalid camera intrinsics",
    );
    expect_err(
        &dir,
        "camera.json",
        "[1, 2]",
        rd,
        "expected an object, found an array",
    );
}

#[test]
fn models_info_errors() {
    let dir = TempDir::new("bop-models-info");
    let rd = |p: &Path| read_models_info(p);
    let f = "models_info.json";
    expect_err(
        &dir,
        f,
        &MODELS_INFO.replace("\"diameter\": 102.099, ", ""),
        rd,
        "object 1: missing key \"diameter\"",
    );
    expect_err(
        &dir,
        f,
        &MODELS_INFO.replace("102.099", "0"),
        rd,
        "object 1: diameter 0 is not positive",
    );
    expect_err(
        &dir,
        f,
        &MODELS_INFO.replace("\"size_x\": 75.8686", "\"size_x\": 0"),
        rd,
        "object 1: bounding box",
    );
    expect_err(
        &dir,
        f,
        &MODELS_INFO.replace("\"1\": {", "\"one\": {"),
        rd,
        "key \"one\" is not an unsigned integer id",
    );
    expect_err(
        &dir,
        f,
        &MODELS_INFO.replace("0, 0, 0, 1]]", "0, 0, 1]]"),
        rd,
        "object 10: key \"symmetries_discrete[0]\": expected 16 numbers, found 15",
    );
    expect_err(
        &dir,
        f,
        &MODELS_INFO.replace("0, 0, 0, 1]]", "0, 0, 0.5, 1]]"),
        rd,
        "symmetries_discrete[0]: last row is not 0 0 0 1",
    );
    expect_err(
        &dir,
        f,
        &MODELS_INFO.replace("[[-0.999964", "[[-1.999964"),
        rd,
        "symmetries_discrete[0] is not a rigid transform",
    );
    expect_err(
        &dir,
        f,
        &MODELS_INFO.replace("\"axis\": [0, 0, 1]", "\"axis\": [0, 0, 0]"),
        rd,
        "object 20: symmetries_continuous[0]: axis is zero",
    );
    expect_err(
        &dir,
        f,
        &MODELS_INFO.replace("\"offset\": [0, 0, 0]", "\"offset\": [0, 0]"),
        rd,
        "symmetries_continuous[0]: key \"offset\": expected 3 numbers, found 2",
    );
}

#[test]
fn scene_file_errors() {
    let dir = TempDir::new("bop-scene");
    let cam = |p: &Path| read_scene_camera(p);
    let gt = |p: &Path| read_scene_gt(p);
    let info = |p: &Path| read_scene_gt_info(p);
    expect_err(
        &dir,
        "scene_camera.json",
        &SCENE_CAMERA.replace("0.0, 0.0, 1.0]", "0.0, 1.0]"),
        cam,
        "image 3: key \"cam_K\": expected 9 numbers, found 8",
    );
    expect_err(
        &dir,
        "scene_camera.json",
        &SCENE_CAMERA.replacen("0.0, 325.2611", "0.5, 325.2611", 1),
        cam,
        "image 3: cam_K: invalid camera intrinsics",
    );
    expect_err(
        &dir,
        "scene_camera.json",
        &SCENE_CAMERA.replace("\"61\"", "\"0061x\""),
        cam,
        "key \"0061x\" is not an unsigned integer id",
    );
    expect_err(
        &dir,
        "scene_camera.json",
        &SCENE_CAMERA.replace("\"61\"", "\"003\""),
        cam,
        "image id 3 appears twice",
    );
    expect_err(
        &dir,
        "scene_gt.json",
        &SCENE_GT.replacen("\"obj_id\": 10", "\"obj\": 10", 1),
        gt,
        "image 3, instance 1: missing key \"obj_id\"",
    );
    expect_err(
        &dir,
        "scene_gt.json",
        &SCENE_GT.replacen("[1.5, -2.0, 900.0]", "[1.5, -2.0]", 1),
        gt,
        "image 3, instance 0: key \"cam_t_m2c\": expected 3 numbers, found 2",
    );
    expect_err(
        &dir,
        "scene_gt.json",
        &SCENE_GT.replacen("[0, -1, 0, 1, 0, 0", "[0, -1, 0, 1, 0, 0.5", 1),
        gt,
        "image 3, instance 1: cam_R_m2c is not a rotation",
    );
    expect_err(
        &dir,
        "scene_gt.json",
        &SCENE_GT.replacen("[1.5, -2.0, 900.0]", "[1.5, null, 900.0]", 1),
        gt,
        "key \"cam_t_m2c\": expected a number, found null",
    );
    expect_err(
        &dir,
        "scene_gt.json",
        r#"{"3": {"obj_id": 1}}"#,
        gt,
        "image 3: expected an array, found an object",
    );
    expect_err(
        &dir,
        "scene_gt_info.json",
        &SCENE_GT_INFO.replacen("\"visib_fract\": 1.0", "\"visib_fract\": 1.5", 1),
        info,
        "image 61, instance 0: visib_fract 1.5 is outside [0, 1]",
    );
    expect_err(
        &dir,
        "scene_gt_info.json",
        &SCENE_GT_INFO.replacen("[388, 164, 34, 45]", "[388, 164, 34]", 1),
        info,
        "image 3, instance 0: key \"bbox_obj\": expected 4 integers",
    );
    expect_err(
        &dir,
        "scene_gt_info.json",
        &SCENE_GT_INFO.replacen("\"px_count_all\": 1127", "\"px_count_all\": 11.5", 1),
        info,
        "key \"px_count_all\": expected an integer, found 11.5",
    );
}

#[test]
fn scene_files_must_agree() {
    let dir = TempDir::new("bop-agree");
    let ds = dataset(&dir);
    // One visibility entry too few for image 3.
    let short = r#"{"3": [{"bbox_obj": [1, 2, 3, 4], "bbox_visib": [1, 2, 3, 4], "px_count_all": 1,
        "px_count_valid": 1, "px_count_visib": 1, "visib_fract": 1.0}],
      "61": [{"bbox_obj": [1, 2, 3, 4], "bbox_visib": [1, 2, 3, 4], "px_count_all": 1,
        "px_count_valid": 1, "px_count_visib": 1, "visib_fract": 1.0}]}"#;
    dir.write("test/000002/scene_gt_info.json", short);
    let s = err_text(ds.scene(2).unwrap_err(), "scene_gt_info.json");
    assert!(
        s.contains("image 3: 1 entries, but scene_gt.json has 2 instances"),
        "{s}"
    );
    // An image without a camera.
    dir.write("test/000002/scene_gt_info.json", SCENE_GT_INFO);
    let one_cam = r#"{"3": {"cam_K": [1, 0, 1, 0, 1, 1, 0, 0, 1]}}"#;
    dir.write("test/000002/scene_camera.json", one_cam);
    let s = err_text(ds.scene(2).unwrap_err(), "scene_camera.json");
    assert!(s.contains("image 61 of scene_gt.json has no camera"), "{s}");
}

#[test]
fn target_errors() {
    let dir = TempDir::new("bop-targets");
    let rd = |p: &Path| read_targets(p);
    let f = TARGETS_BOP19_FILE;
    expect_err(
        &dir,
        f,
        &TARGETS.replacen("\"inst_count\": 1, ", "", 1),
        rd,
        "target 0: missing key \"inst_count\"",
    );
    expect_err(
        &dir,
        f,
        &TARGETS.replacen("\"inst_count\": 2", "\"inst_count\": 0", 1),
        rd,
        "target 2: inst_count is 0",
    );
    expect_err(
        &dir,
        f,
        &TARGETS.replacen("\"obj_id\": 10", "\"obj_id\": 1", 1),
        rd,
        "target 1: repeats scene 2 image 3 object 1",
    );
    expect_err(
        &dir,
        f,
        r#"{"im_id": 3}"#,
        rd,
        "expected an array, found an object",
    );
    expect_err(
        &dir,
        f,
        "[1]",
        rd,
        "target 0: expected an object, found a number",
    );
}
