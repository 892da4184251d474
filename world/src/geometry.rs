//! Static geometry: polygon checks, and the walls (area outline plus obstacles) as one parry2d polyline.

use glam::Vec2;
use parry2d::math::Vector;
use parry2d::query::PointQuery;
use parry2d::shape::Polyline;

/// What is wrong with a polygon, if anything.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PolygonProblem {
    TooFewVertices,
    NotFinite,
    ZeroArea,
    SelfIntersecting { edge_a: usize, edge_b: usize },
}

/// Signed area (positive when counter-clockwise).
pub fn signed_area(polygon: &[[f32; 2]]) -> f64 {
    let n = polygon.len();
    (0..n)
        .map(|i| {
            let a = polygon[i];
            let b = polygon[(i + 1) % n];
            a[0] as f64 * b[1] as f64 - b[0] as f64 * a[1] as f64
        })
        .sum::<f64>()
        * 0.5
}

/// Axis-aligned bounds `(min, max)` of a point list.
pub fn bounds(points: &[[f32; 2]]) -> (Vec2, Vec2) {
    points
        .iter()
        .fold((Vec2::INFINITY, Vec2::NEG_INFINITY), |(min, max), &p| {
            (min.min(p.into()), max.max(p.into()))
        })
}

fn orient(a: [f32; 2], b: [f32; 2], c: [f32; 2]) -> f64 {
    (b[0] as f64 - a[0] as f64) * (c[1] as f64 - a[1] as f64)
        - (b[1] as f64 - a[1] as f64) * (c[0] as f64 - a[0] as f64)
}

fn on_segment(a: [f32; 2], b: [f32; 2], p: [f32; 2]) -> bool {
    p[0] >= a[0].min(b[0])
        && p[0] <= a[0].max(b[0])
        && p[1] >= a[1].min(b[1])
        && p[1] <= a[1].max(b[1])
}

/// Whether closed segments `ab` and `cd` share a point.
pub fn segments_touch(a: [f32; 2], b: [f32; 2], c: [f32; 2], d: [f32; 2]) -> bool {
    let d1 = orient(c, d, a);
    let d2 = orient(c, d, b);
    let d3 = orient(a, b, c);
    let d4 = orient(a, b, d);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    (d1 == 0.0 && on_segment(c, d, a))
        || (d2 == 0.0 && on_segment(c, d, b))
        || (d3 == 0.0 && on_segment(a, b, c))
        || (d4 == 0.0 && on_segment(a, b, d))
}

/// The first problem with a polygon (vertex count, finiteness, area, simplicity), or `None`.
pub fn polygon_problem(polygon: &[[f32; 2]]) -> Option<PolygonProblem> {
    let n = polygon.len();
    if n < 3 {
        return Some(PolygonProblem::TooFewVertices);
    }
    if !polygon.iter().all(|p| p[0].is_finite() && p[1].is_finite()) {
        return Some(PolygonProblem::NotFinite);
    }
    for i in 0..n {
        let (a, b) = (polygon[i], polygon[(i + 1) % n]);
        if a == b {
            return Some(PolygonProblem::SelfIntersecting {
                edge_a: i,
                edge_b: i,
            });
        }
        for j in i + 1..n {
            // Neighbouring edges share a vertex by construction: skip that pair.
            if j == i + 1 || (i == 0 && j == n - 1) {
                continue;
            }
            let (c, d) = (polygon[j], polygon[(j + 1) % n]);
            if segments_touch(a, b, c, d) {
                return Some(PolygonProblem::SelfIntersecting {
                    edge_a: i,
                    edge_b: j,
                });
            }
        }
    }
    if signed_area(polygon).abs() < 1e-9 {
        return Some(PolygonProblem::ZeroArea);
    }
    None
}

/// Whether any edge of `a` touches any edge of `b`.
pub fn polygons_cross(a: &[[f32; 2]], b: &[[f32; 2]]) -> bool {
    let (na, nb) = (a.len(), b.len());
    (0..na).any(|i| (0..nb).any(|j| segments_touch(a[i], a[(i + 1) % na], b[j], b[(j + 1) % nb])))
}

/// Even-odd point-in-polygon test (`polygon` as a scenario's vertices or as `Vec2`s).
pub fn point_in_polygon<P: Copy + Into<Vec2>>(p: impl Into<Vec2>, polygon: &[P]) -> bool {
    let p: Vec2 = p.into();
    let n = polygon.len();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (pi, pj): (Vec2, Vec2) = (polygon[i].into(), polygon[j].into());
        if (pi[1] > p[1]) != (pj[1] > p[1]) {
            let x = pj[0] + (p[1] - pj[1]) / (pi[1] - pj[1]) * (pi[0] - pj[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// The walls of an area: the outer outline and every obstacle outline, as one parry2d polyline for distance
/// queries, plus the polygons for inside tests.
#[derive(Clone)]
pub struct Walls {
    outer: Vec<Vec2>,
    obstacles: Vec<Vec<Vec2>>,
    polyline: Polyline,
}

impl Walls {
    pub fn new(outer: &[[f32; 2]], obstacles: &[Vec<[f32; 2]>]) -> Walls {
        let mut vertices = Vec::new();
        let mut indices = Vec::new();
        for ring in std::iter::once(outer).chain(obstacles.iter().map(|o| o.as_slice())) {
            let base = vertices.len() as u32;
            let n = ring.len() as u32;
            vertices.extend(ring.iter().map(|p| Vector::new(p[0], p[1])));
            indices.extend((0..n).map(|i| [base + i, base + (i + 1) % n]));
        }
        let points = |ring: &[[f32; 2]]| ring.iter().map(|&p| Vec2::from(p)).collect::<Vec<_>>();
        Walls {
            outer: points(outer),
            obstacles: obstacles.iter().map(|o| points(o)).collect(),
            polyline: Polyline::new(vertices, Some(indices)),
        }
    }

    /// Whether `p` is inside the outer outline and outside every obstacle.
    pub fn inside(&self, p: Vec2) -> bool {
        point_in_polygon(p, &self.outer) && !self.obstacles.iter().any(|o| point_in_polygon(p, o))
    }

    /// Distance from `p` to the nearest wall segment (parry2d polyline projection).
    pub fn distance(&self, p: Vec2) -> f32 {
        self.polyline
            .distance_to_local_point(Vector::new(p[0], p[1]), false)
    }

    /// The nearest point on any wall segment to `p`.
    pub fn nearest_point(&self, p: Vec2) -> Vec2 {
        let projection = self
            .polyline
            .project_local_point(Vector::new(p[0], p[1]), false);
        Vec2::new(projection.point[0], projection.point[1])
    }

    pub fn outer(&self) -> &[Vec2] {
        &self.outer
    }

    pub fn obstacles(&self) -> &[Vec<Vec2>] {
        &self.obstacles
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bowtie_is_self_intersecting_and_square_is_not() {
        let bowtie = [[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]];
        assert!(matches!(
            polygon_problem(&bowtie),
            Some(PolygonProblem::SelfIntersecting { .. })
        ));
        let square = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        assert_eq!(polygon_problem(&square), None);
        assert!((signed_area(&square) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn wall_distance_and_inside() {
        let outer = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]];
        let hole = vec![[4.0, 4.0], [6.0, 4.0], [6.0, 6.0], [4.0, 6.0]];
        let walls = Walls::new(&outer, &[hole]);
        assert!(walls.inside(Vec2::new(1.0, 1.0)));
        assert!(!walls.inside(Vec2::new(5.0, 5.0)));
        assert!(!walls.inside(Vec2::new(11.0, 5.0)));
        assert!((walls.distance(Vec2::new(1.0, 5.0)) - 1.0).abs() < 1e-5);
        assert!((walls.distance(Vec2::new(3.0, 5.0)) - 1.0).abs() < 1e-5);
        assert!(
            walls
                .nearest_point(Vec2::new(3.0, 5.0))
                .distance(Vec2::new(4.0, 5.0))
                < 1e-5
        );
        assert!(
            walls
                .nearest_point(Vec2::new(9.5, 9.0))
                .distance(Vec2::new(10.0, 9.0))
                < 1e-5
        );
    }
}
