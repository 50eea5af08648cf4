//! The numbers behind the figures: decimation of long series, axis ranges, and the
//! pixel-space simplification and length of drawn paths.

/// At most this many points (plus two per gap of non-finite samples) are drawn per series.
pub const MAX_POINTS_PER_SERIES: usize = 4000;

/// A decimated series: runs of finite points, broken where samples were non-finite.
pub(super) type Segments = Vec<Vec<(f64, f64)>>;

/// Largest distance, px, a dropped point may lie from the simplified line.
pub(super) const SIMPLIFY_TOLERANCE_PX: f64 = 0.4;

/// Decimates `points` to at most `max_points` points (plus two per gap) by keeping
/// the minimum and the maximum of each of `max_points / 2` consecutive buckets, in
/// their original order. Points with a non-finite coordinate are dropped and break
/// the series into segments. Series of at most `max_points` samples are kept whole.
pub(super) fn decimate_min_max(points: &[(f64, f64)], max_points: usize) -> Segments {
    let buckets = (max_points / 2).max(1);
    let bucket_len = if points.len() <= max_points {
        1
    } else {
        points.len().div_ceil(buckets)
    };

    // Pushes the bucket's extrema (indices into `chunk`) in time order.
    fn flush(chunk: &[(f64, f64)], extrema: Option<(usize, usize)>, out: &mut Vec<(f64, f64)>) {
        if let Some((lo, hi)) = extrema {
            let (first, second) = if lo <= hi { (lo, hi) } else { (hi, lo) };
            out.push(chunk[first]);
            if second != first {
                out.push(chunk[second]);
            }
        }
    }

    let mut segments = Vec::new();
    let mut current = Vec::new();
    for chunk in points.chunks(bucket_len) {
        let mut extrema: Option<(usize, usize)> = None;
        for (i, &(t, y)) in chunk.iter().enumerate() {
            if t.is_finite() && y.is_finite() {
                extrema = Some(match extrema {
                    None => (i, i),
                    Some((lo, hi)) => (
                        if y < chunk[lo].1 { i } else { lo },
                        if y > chunk[hi].1 { i } else { hi },
                    ),
                });
            } else {
                flush(chunk, extrema.take(), &mut current);
                if !current.is_empty() {
                    segments.push(std::mem::take(&mut current));
                }
            }
        }
        flush(chunk, extrema, &mut current);
    }
    if !current.is_empty() {
        segments.push(current);
    }
    segments
}

/// The finite minimum and maximum of `values`, or `None` if there is no finite value.
pub(super) fn finite_extent(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// The y-range of a subplot: the finite extent padded by 8 %, at least
/// `2 * min_half_span` wide, and `[-1, 1]` if there is no finite value at all.
pub(super) fn value_range(values: impl Iterator<Item = f64>, min_half_span: f64) -> (f64, f64) {
    let Some((lo, hi)) = finite_extent(values) else {
        return (-1.0, 1.0);
    };
    // Halves first, so that neither the centre nor the span overflows.
    let mid = lo / 2.0 + hi / 2.0;
    let half = ((hi / 2.0 - lo / 2.0) * 1.08)
        .max(min_half_span)
        .max(mid.abs() * 1e-9);
    usable_range(mid - half, mid + half, lo, hi)
}

/// `(a, b)` if it is a finite, nonempty range; otherwise (only for values near
/// `f64::MAX`) a finite range built from the clamped data extent `lo..hi`.
pub(super) fn usable_range(a: f64, b: f64, lo: f64, hi: f64) -> (f64, f64) {
    if a.is_finite() && b.is_finite() && a < b {
        return (a, b);
    }
    let clamp = |v: f64| v.clamp(-f64::MAX / 4.0, f64::MAX / 4.0);
    let (lo, hi) = (clamp(lo), clamp(hi));
    if lo < hi {
        (lo, hi)
    } else {
        (lo - lo.abs() / 2.0 - 1.0, hi + hi.abs() / 2.0 + 1.0)
    }
}

/// The time axis: the finite extent of `t`, widened to 1 s around a lone time.
pub(super) fn time_range(times: impl Iterator<Item = f64>) -> (f64, f64) {
    let Some((lo, hi)) = finite_extent(times) else {
        return (0.0, 1.0);
    };
    let mid = lo / 2.0 + hi / 2.0;
    if hi / 2.0 - lo / 2.0 > 1e-9 * mid.abs().max(1.0) {
        usable_range(lo, hi, lo, hi)
    } else {
        let half = 0.5 * mid.abs().max(1.0);
        usable_range(mid - half, mid + half, lo, hi)
    }
}

/// Pixels per data unit on each axis of a plotting area `size` px large that
/// spans `span` data units on each axis.
pub(super) fn pixels_per_unit(size: (u32, u32), span: (f64, f64)) -> (f64, f64) {
    (f64::from(size.0) / span.0, f64::from(size.1) / span.1)
}

/// The on-screen length of `segments`, px; `scale` is pixels per data unit.
pub(super) fn path_length_px(segments: &[Vec<(f64, f64)>], scale: (f64, f64)) -> f64 {
    segments
        .iter()
        .flat_map(|s| s.windows(2))
        .map(|w| ((w[1].0 - w[0].0) * scale.0).hypot((w[1].1 - w[0].1) * scale.1))
        .filter(|d| d.is_finite())
        .sum()
}

/// Every segment simplified with [`simplify_in_pixels`] at [`SIMPLIFY_TOLERANCE_PX`].
pub(super) fn simplify_segments(segments: &[Vec<(f64, f64)>], scale: (f64, f64)) -> Segments {
    segments
        .iter()
        .map(|segment| simplify_in_pixels(segment, scale, SIMPLIFY_TOLERANCE_PX))
        .collect()
}

/// Ramer-Douglas-Peucker simplification in pixel space: drops the points that lie
/// within `tolerance` px of the line through the points kept around them. Sub-pixel
/// steps otherwise make plotters' thick-line polygons spiky, and the SVGs larger.
/// `scale` is pixels per data unit on each axis; extrema are kept since they stick out.
pub(super) fn simplify_in_pixels(
    points: &[(f64, f64)],
    scale: (f64, f64),
    tolerance: f64,
) -> Vec<(f64, f64)> {
    let n = points.len();
    if n <= 2 || !(scale.0.is_finite() && scale.1.is_finite()) {
        return points.to_vec();
    }
    let px = |i: usize| (points[i].0 * scale.0, points[i].1 * scale.1);
    let mut keep = vec![false; n];
    keep[0] = true;
    keep[n - 1] = true;
    let mut stack = vec![(0, n - 1)];
    while let Some((a, b)) = stack.pop() {
        if b <= a + 1 {
            continue;
        }
        let (pa, pb) = (px(a), px(b));
        let (dx, dy) = (pb.0 - pa.0, pb.1 - pa.1);
        let len = dx.hypot(dy);
        let mut far = (0.0, a);
        for i in a + 1..b {
            let p = px(i);
            let d = if len > 0.0 {
                ((p.0 - pa.0) * dy - (p.1 - pa.1) * dx).abs() / len
            } else {
                (p.0 - pa.0).hypot(p.1 - pa.1)
            };
            if d > far.0 {
                far = (d, i);
            }
        }
        if far.0 > tolerance {
            keep[far.1] = true;
            stack.push((a, far.1));
            stack.push((far.1, b));
        }
    }
    points
        .iter()
        .zip(keep)
        .filter_map(|(p, k)| k.then_some(*p))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_records_are_decimated_keeping_extrema() {
        let n = 100_000;
        let mut points: Vec<(f64, f64)> = (0..n)
            .map(|k| (k as f64, (k as f64 * 1e-3).sin()))
            .collect();
        points[12_345].1 = 50.0;
        points[67_890].1 = -50.0;
        let segments = decimate_min_max(&points, MAX_POINTS_PER_SERIES);
        assert_eq!(segments.len(), 1);
        let kept = &segments[0];
        assert!(kept.len() <= MAX_POINTS_PER_SERIES, "{}", kept.len());
        assert!(kept.contains(&(12_345.0, 50.0)));
        assert!(kept.contains(&(67_890.0, -50.0)));
        assert!(kept.windows(2).all(|w| w[0].0 < w[1].0), "time order kept");
        assert_eq!(kept.first().map(|p| p.0), Some(0.0));

        let short: Vec<(f64, f64)> = (0..100).map(|k| (k as f64, 1.0)).collect();
        assert_eq!(
            decimate_min_max(&short, MAX_POINTS_PER_SERIES),
            vec![short.clone()]
        );
    }

    #[test]
    fn non_finite_samples_break_the_series() {
        let points = [
            (0.0, 1.0),
            (1.0, f64::NAN),
            (2.0, 2.0),
            (f64::INFINITY, 3.0),
            (4.0, 4.0),
        ];
        assert_eq!(
            decimate_min_max(&points, MAX_POINTS_PER_SERIES),
            vec![vec![(0.0, 1.0)], vec![(2.0, 2.0)], vec![(4.0, 4.0)]]
        );
        assert_eq!(decimate_min_max(&[(0.0, f64::NAN)], 10), Segments::new());
    }

    #[test]
    fn simplification_keeps_shape_and_drops_collinear_points() {
        let line: Vec<(f64, f64)> = (0..1000).map(|k| (k as f64, 2.0 * k as f64)).collect();
        assert_eq!(
            simplify_in_pixels(&line, (1.0, 1.0), 0.4),
            vec![(0.0, 0.0), (999.0, 1998.0)]
        );
        let mut peak: Vec<(f64, f64)> = (0..1000).map(|k| (k as f64, 0.0)).collect();
        peak[500].1 = 3.0;
        let kept = simplify_in_pixels(&peak, (1.0, 1.0), 0.4);
        assert!(kept.contains(&(500.0, 3.0)), "{kept:?}");
        assert!(kept.len() <= 5, "{kept:?}");
        assert_eq!(simplify_in_pixels(&peak, (f64::INFINITY, 1.0), 0.4), peak);
    }

    #[test]
    fn ranges_are_finite_and_nonzero() {
        assert_eq!(value_range([].into_iter(), 0.1), (-1.0, 1.0));
        let (a, b) = value_range([2.0, 2.0, f64::NAN].into_iter(), 0.1);
        assert!(a < 2.0 && 2.0 < b && b - a >= 0.2 - 1e-12);
        let (a, b) = value_range([-f64::MAX, f64::MAX].into_iter(), 0.1);
        assert!(a.is_finite() && b.is_finite() && a < b);
        let (a, b) = time_range([3.0].into_iter());
        assert!(a < 3.0 && 3.0 < b);
        let (a, b) = time_range([f64::NAN].into_iter());
        assert!(a < b);
        for v in [f64::MAX, -f64::MAX, f64::MIN_POSITIVE, 0.0, 1e300] {
            let (a, b) = value_range([v].into_iter(), 0.1);
            assert!(a.is_finite() && b.is_finite() && a < b, "{v}: {a} {b}");
            let (a, b) = time_range([v].into_iter());
            assert!(a.is_finite() && b.is_finite() && a < b, "{v}: {a} {b}");
        }
        let (a, b) = time_range([-f64::MAX, f64::MAX].into_iter());
        assert!(a.is_finite() && b.is_finite() && a < b);
    }
}
