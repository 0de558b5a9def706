//! Mesh hulls with many vertices are bounded: at most `MAX_HULL_VERTICES`, rounded by a border
//! so that they contain every vertex of the mesh (a state free for them is free for the mesh).

use homearm_test_support::third_party_robot;
use homearm_urdf::geometry::{MAX_HULL_VERTICES, bounded_hull};
use homearm_urdf::{Geometry, LoadOptions, RobotModel};
use parry3d_f64::math as pm;

#[test]
fn bounded_hulls_contain_their_meshes_within_a_small_border() {
    let mut simplified = 0;
    for urdf in ["panda/panda.urdf", "kuka_iiwa/model.urdf"] {
        let model = RobotModel::from_urdf_file(&third_party_robot(urdf), &LoadOptions::default()).unwrap();
        for link in &model.links {
            for shape in &link.collision {
                let Geometry::ConvexHull { points, mesh } = &shape.geometry else {
                    continue;
                };
                let pts: Vec<pm::Vector> = points.iter().map(|p| pm::Vector::new(p.x, p.y, p.z)).collect();
                let (hull, border) = bounded_hull(&pts).expect("a hull");
                for p in &pts {
                    let d = hull.distance_to_local_point(*p, true);
                    assert!(d <= 1e-9, "{}: a vertex {d} m outside", mesh.display());
                }
                assert!(border < 0.006, "{}: border {border} m", mesh.display());
                if border > 0.0 {
                    simplified += 1;
                    eprintln!(
                        "{}: {} vertices, border {:.2} mm",
                        mesh.display(),
                        points.len(),
                        border * 1e3
                    );
                    let inner = hull
                        .as_round_convex_polyhedron()
                        .expect("rounded")
                        .inner_shape
                        .points()
                        .len();
                    assert!(inner <= MAX_HULL_VERTICES, "{inner}");
                }
                // The link's own shape is that hull.
                assert!(shape.bounding_radius >= border);
            }
        }
    }
    assert!(
        simplified >= 4,
        "the Panda's big hulls were bounded: {simplified}"
    );
}
