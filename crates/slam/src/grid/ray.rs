//! Exact grid traversal of a ray (Amanatides & Woo 1987): every cell the segment passes
//! through, in order. Hand-written because it is ten lines and sits in the hot loop.

/// Calls `f(x, y)` for each cell crossed by the segment from `(x0, y0)` to `(x1, y1)`, both
/// given in cell units (cell `i` spans `[i, i+1)`), starting with the cell of the start
/// point. The end cell is visited only when `include_end` is true.
#[inline]
pub fn for_each_ray_cell(
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
    include_end: bool,
    mut f: impl FnMut(i32, i32),
) {
    let (mut cx, mut cy) = (super::to_cell(x0), super::to_cell(y0));
    let (ex, ey) = (super::to_cell(x1), super::to_cell(y1));
    let dx = x1 - x0;
    let dy = y1 - y0;
    let step_x = if dx > 0.0 { 1 } else { -1 };
    let step_y = if dy > 0.0 { 1 } else { -1 };
    let t_delta_x = if dx == 0.0 {
        f64::INFINITY
    } else {
        1.0 / dx.abs()
    };
    let t_delta_y = if dy == 0.0 {
        f64::INFINITY
    } else {
        1.0 / dy.abs()
    };
    let mut t_max_x = if dx > 0.0 {
        (f64::from(cx) + 1.0 - x0) * t_delta_x
    } else if dx < 0.0 {
        (x0 - f64::from(cx)) * t_delta_x
    } else {
        f64::INFINITY
    };
    let mut t_max_y = if dy > 0.0 {
        (f64::from(cy) + 1.0 - y0) * t_delta_y
    } else if dy < 0.0 {
        (y0 - f64::from(cy)) * t_delta_y
    } else {
        f64::INFINITY
    };
    // Exactly |Δx| + |Δy| steps reach the end cell; counting them guards against rounding.
    let mut remaining_x = (i64::from(ex) - i64::from(cx)).abs();
    let mut remaining_y = (i64::from(ey) - i64::from(cy)).abs();
    loop {
        if remaining_x == 0 && remaining_y == 0 {
            if include_end {
                f(cx, cy);
            }
            return;
        }
        f(cx, cy);
        if remaining_y == 0 || (remaining_x > 0 && t_max_x < t_max_y) {
            cx += step_x;
            t_max_x += t_delta_x;
            remaining_x -= 1;
        } else {
            cy += step_y;
            t_max_y += t_delta_y;
            remaining_y -= 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cells(x0: f64, y0: f64, x1: f64, y1: f64, end: bool) -> Vec<(i32, i32)> {
        let mut v = Vec::new();
        for_each_ray_cell(x0, y0, x1, y1, end, |x, y| v.push((x, y)));
        v
    }

    #[test]
    fn horizontal_and_vertical() {
        assert_eq!(
            cells(0.5, 0.5, 3.5, 0.5, true),
            vec![(0, 0), (1, 0), (2, 0), (3, 0)]
        );
        assert_eq!(
            cells(0.5, 0.5, 3.5, 0.5, false),
            vec![(0, 0), (1, 0), (2, 0)]
        );
        assert_eq!(
            cells(0.5, 0.5, 0.5, -2.5, true),
            vec![(0, 0), (0, -1), (0, -2), (0, -3)]
        );
    }

    #[test]
    fn diagonal_is_four_connected_and_ends_at_end() {
        let v = cells(0.2, 0.3, 7.9, 4.1, true);
        assert_eq!(v.first(), Some(&(0, 0)));
        assert_eq!(v.last(), Some(&(7, 4)));
        assert_eq!(v.len(), 7 + 4 + 1);
        for w in v.windows(2) {
            assert_eq!((w[0].0 - w[1].0).abs() + (w[0].1 - w[1].1).abs(), 1);
        }
    }

    #[test]
    fn same_cell() {
        assert_eq!(cells(0.2, 0.3, 0.7, 0.9, true), vec![(0, 0)]);
        assert!(cells(0.2, 0.3, 0.7, 0.9, false).is_empty());
    }
}
