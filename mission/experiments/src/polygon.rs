//! Is the polygon the robots form (in id order, closed) self-intersecting? Fig. 4's criterion
//! of an implausible deformation.

use mission::Vec3;

/// Twice the signed area of triangle (a, b, c): > 0 counter-clockwise.
fn orient(a: Vec3, b: Vec3, c: Vec3) -> f64 {
    (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x)
}

/// Whether segments [p1, p2] and [q1, q2] share a point (touching or collinear overlap count).
pub fn segments_intersect(p1: Vec3, p2: Vec3, q1: Vec3, q2: Vec3) -> bool {
    let d1 = orient(q1, q2, p1);
    let d2 = orient(q1, q2, p2);
    let d3 = orient(p1, p2, q1);
    let d4 = orient(p1, p2, q2);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0)) && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0)) {
        return true;
    }
    let on = |a: Vec3, b: Vec3, c: Vec3, d: f64| {
        d == 0.0 && c.x >= a.x.min(b.x) && c.x <= a.x.max(b.x) && c.y >= a.y.min(b.y) && c.y <= a.y.max(b.y)
    };
    on(q1, q2, p1, d1) || on(q1, q2, p2, d2) || on(p1, p2, q1, d3) || on(p1, p2, q2, d4)
}

/// Whether the closed polygon q_0 q_1 … q_{N−1} q_0 crosses or touches itself: any two edges
/// that are not neighbours share a point. O(N²), fine for the teams of Sec. VI.
pub fn self_intersects(q: &[Vec3]) -> bool {
    let n = q.len();
    if n < 4 {
        return false;
    }
    for i in 0..n {
        for j in i + 2..n {
            // Edges i and j are neighbours when they share a vertex (the last and the first).
            if i == 0 && j == n - 1 {
                continue;
            }
            if segments_intersect(q[i], q[(i + 1) % n], q[j], q[(j + 1) % n]) {
                return true;
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    fn poly(p: &[(f64, f64)]) -> Vec<Vec3> {
        p.iter().map(|&(x, y)| Vec3::new(x, y, 0.0)).collect()
    }

    #[test]
    fn convex_and_concave_simple_polygons_do_not_self_intersect() {
        assert!(!self_intersects(&poly(&[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)])));
        // An arrow head: concave but simple.
        assert!(!self_intersects(&poly(&[(0.0, 0.0), (2.0, 1.0), (0.0, 2.0), (0.7, 1.0)])));
        // Clockwise order is just as simple.
        assert!(!self_intersects(&poly(&[(0.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, 0.0)])));
    }

    #[test]
    fn bow_tie_and_pentagram_self_intersect() {
        assert!(self_intersects(&poly(&[(0.0, 0.0), (1.0, 1.0), (1.0, 0.0), (0.0, 1.0)])));
        let star: Vec<(f64, f64)> = (0..5)
            .map(|k| {
                let a = std::f64::consts::TAU * (2 * k) as f64 / 5.0;
                (a.cos(), a.sin())
            })
            .collect();
        assert!(self_intersects(&poly(&star)));
    }

    #[test]
    fn a_vertex_touching_a_far_edge_counts_as_intersecting() {
        // Vertex 3 lies on edge 0→1 (edges 0 and 2 touch).
        assert!(self_intersects(&poly(&[(0.0, 0.0), (4.0, 0.0), (4.0, 2.0), (2.0, 0.0)])));
        // A collapsed polygon (all points on a line) overlaps itself.
        assert!(self_intersects(&poly(&[(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (3.0, 0.0)])));
    }
}
