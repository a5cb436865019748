use super::*;
use proptest::prelude::*;

fn arb_rotation_vector() -> impl Strategy<Value = Vector3<f64>> {
    // Angles below pi - 1e-3: log is unique there.
    (
        -1.0f64..1.0,
        -1.0f64..1.0,
        -1.0f64..1.0,
        0.0f64..(std::f64::consts::PI - 1e-3),
    )
        .prop_filter("axis must not vanish", |(x, y, z, _)| {
            (x * x + y * y + z * z) > 1e-6
        })
        .prop_map(|(x, y, z, a)| Vector3::new(x, y, z).normalize() * a)
}

fn arb_pose() -> impl Strategy<Value = Pose> {
    (
        arb_rotation_vector(),
        -100.0f64..100.0,
        -100.0f64..100.0,
        -100.0f64..100.0,
    )
        .prop_map(|(w, x, y, z)| Pose::from_parts(Translation3::new(x, y, z), so3_exp(&w)))
}

fn assert_pose_close(a: &Pose, b: &Pose, tol: f64) {
    let d = a.inverse() * b;
    assert!(
        d.translation.vector.norm() < tol,
        "translation differs: {a} vs {b}"
    );
    assert!(
        rotation_angle_rad(&d.rotation) < tol,
        "rotation differs: {a} vs {b}"
    );
}

proptest! {
    #[test]
    fn exp_log_round_trip(w in arb_rotation_vector()) {
        let back = so3_log(&so3_exp(&w));
        prop_assert!((back - w).norm() < 1e-9, "{w} -> {back}");
    }

    #[test]
    fn inverse_composes_to_identity(p in arb_pose()) {
        assert_pose_close(&(p * p.inverse()), &Pose::identity(), 1e-9);
        assert_pose_close(&(p.inverse() * p), &Pose::identity(), 1e-9);
    }

    #[test]
    fn composition_is_associative_and_relative_integrates(a in arb_pose(), b in arb_pose(), c in arb_pose()) {
        assert_pose_close(&((a * b) * c), &(a * (b * c)), 1e-7);
        let rel_ab = relative_pose(&a, &b);
        let rel_bc = relative_pose(&b, &c);
        let chain = integrate_relative_poses(&a, &[rel_ab, rel_bc]);
        assert_pose_close(&chain[1], &b, 1e-7);
        assert_pose_close(&chain[2], &c, 1e-7);
    }

    #[test]
    fn euler_round_trip_away_from_gimbal_lock(
        rx in -3.1f64..3.1, ry in -1.5f64..1.5, rz in -3.1f64..3.1
    ) {
        let q = rotation_from_euler_zyx([rx, ry, rz]);
        let e = euler_zyx_from_rotation(&q);
        prop_assert!((e[0] - rx).abs() < 1e-9 && (e[1] - ry).abs() < 1e-9 && (e[2] - rz).abs() < 1e-9,
            "{:?} vs {:?}", e, [rx, ry, rz]);
    }

    #[test]
    fn quaternion_xyzw_round_trip(p in arb_pose()) {
        let t = p.translation.vector;
        let q = quaternion_xyzw(&p.rotation);
        let back = pose_from_translation_quaternion_xyzw([t.x, t.y, t.z], q).unwrap();
        assert_pose_close(&p, &back, 1e-12);
    }

    #[test]
    fn kitti_matrix_round_trip(p in arb_pose()) {
        assert_pose_close(&p, &pose_from_row_major_3x4(&row_major_3x4(&p)), 1e-9);
    }

    #[test]
    fn translation_euler_round_trip(p in arb_pose()) {
        assert_pose_close(&p, &pose_from_translation_euler(&pose_to_translation_euler(&p)), 1e-9);
    }

    #[test]
    fn slerp_endpoints_and_midpoint(a in arb_pose(), b in arb_pose()) {
        assert_pose_close(&interpolate_pose(&a, &b, 0.0), &a, 1e-9);
        assert_pose_close(&interpolate_pose(&a, &b, 1.0), &b, 1e-9);
        let mid = interpolate_pose(&a, &b, 0.5);
        let half_a = rotation_angle_rad(&(a.rotation.inverse() * mid.rotation));
        let half_b = rotation_angle_rad(&(mid.rotation.inverse() * b.rotation));
        prop_assert!((half_a - half_b).abs() < 1e-7);
    }
}

#[test]
fn euler_matches_explicit_matrix_product() {
    // R = Rz * Ry * Rx, checked against hand-written elementary matrices.
    let (rx, ry, rz) = (0.3f64, -0.2f64, 1.1f64);
    let mx = Matrix3::new(
        1.0,
        0.0,
        0.0,
        0.0,
        rx.cos(),
        -rx.sin(),
        0.0,
        rx.sin(),
        rx.cos(),
    );
    let my = Matrix3::new(
        ry.cos(),
        0.0,
        ry.sin(),
        0.0,
        1.0,
        0.0,
        -ry.sin(),
        0.0,
        ry.cos(),
    );
    let mz = Matrix3::new(
        rz.cos(),
        -rz.sin(),
        0.0,
        rz.sin(),
        rz.cos(),
        0.0,
        0.0,
        0.0,
        1.0,
    );
    let expected = mz * my * mx;
    let got = rotation_from_euler_zyx([rx, ry, rz]).to_rotation_matrix();
    assert!((got.matrix() - expected).norm() < 1e-12);
}

#[test]
fn log_of_half_turn_has_angle_pi() {
    let q = so3_exp(&Vector3::new(0.0, 0.0, std::f64::consts::PI));
    assert!((rotation_angle_rad(&q) - std::f64::consts::PI).abs() < 1e-9);
}

#[test]
fn interpolator_respects_range_and_gaps() {
    let times = [0i64, 10, 1000];
    let poses = [
        Pose::identity(),
        Pose::translation(1.0, 0.0, 0.0),
        Pose::translation(2.0, 0.0, 0.0),
    ];
    let it = PoseInterpolator::new(&times, &poses);
    assert!(it.at(-1, 100).is_none());
    assert!(it.at(1001, 100).is_none());
    let mid = it.at(5, 100).unwrap();
    assert!((mid.translation.vector.x - 0.5).abs() < 1e-12);
    assert!(
        it.at(500, 100).is_none(),
        "a gap longer than the limit gives no pose"
    );
    assert!(it.at(1000, 100).is_some());
}

#[test]
fn interpolator_over_stamped_poses_matches_the_split_lists() {
    let times = [0i64, 10, 1000, 1010];
    let poses = [
        Pose::identity(),
        Pose::translation(1.0, 0.0, 0.0),
        Pose::from_parts(
            Pose::translation(2.0, 1.0, 0.0).translation,
            so3_exp(&Vector3::new(0.0, 0.0, 0.5)),
        ),
        Pose::translation(3.0, 0.0, 0.0),
    ];
    let stamped: Vec<crate::sensors::PoseStamped> = times
        .iter()
        .zip(&poses)
        .map(|(&t_ns, &world_from_body)| crate::sensors::PoseStamped {
            t_ns,
            world_from_body,
        })
        .collect();
    let (a, b) = (
        PoseInterpolator::new(&times, &poses),
        PoseInterpolator::stamped(&stamped),
    );
    for t in [-1i64, 0, 3, 10, 11, 500, 999, 1000, 1005, 1010, 1011] {
        for gap in [5i64, 100, 10_000] {
            let (x, y) = (a.at(t, gap), b.at(t, gap));
            assert_eq!(x.is_some(), y.is_some(), "t {t}, gap {gap}");
            if let (Some(x), Some(y)) = (x, y) {
                assert_eq!(x.to_homogeneous(), y.to_homogeneous(), "t {t}, gap {gap}");
            }
        }
    }
}

#[test]
fn body_from_camera_maps_optical_axis_forward() {
    let r = body_from_camera_forward_rotation();
    let z_cam_in_body = r * Vector3::z();
    let x_cam_in_body = r * Vector3::x();
    let y_cam_in_body = r * Vector3::y();
    assert!((z_cam_in_body - Vector3::x()).norm() < 1e-12);
    assert!((x_cam_in_body + Vector3::y()).norm() < 1e-12);
    assert!((y_cam_in_body + Vector3::z()).norm() < 1e-12);
}
