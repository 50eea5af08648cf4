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

/// At most this many labelled ticks on a time axis.
pub(super) const MAX_TIME_TICKS: usize = 12;

/// A time axis: its range and its labelled ticks, the last one at the range's end.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct TimeAxis {
    pub(super) range: (f64, f64),
    /// Ascending, inside `range`; whole multiples of one 1-2-5 step.
    pub(super) ticks: Vec<f64>,
    /// Half way between the ticks, for the light grid lines.
    pub(super) light_ticks: Vec<f64>,
}

/// The time axis of a run's figures: the finite extent of `times` and of `end_s`
/// (when the run ended: a record's last sample is one period before its end, so
/// the samples alone stop short of it), widened outwards to whole steps of the
/// 1-2-5 series that give at most [`MAX_TIME_TICKS`] ticks. The axis thus starts
/// and ends on a labelled tick: a 10 s run at 1 kHz (last sample 9.999 s) reads
/// 0 to 10, not 0 to 9.
pub(super) fn time_axis(times: impl Iterator<Item = f64>, end_s: Option<f64>) -> TimeAxis {
    let (lo, hi) = time_range(times.chain(end_s));
    let span = hi - lo;
    let plain = || TimeAxis {
        range: (lo, hi),
        ticks: vec![lo, hi],
        light_ticks: Vec::new(),
    };
    if !(span.is_finite() && span > 0.0) {
        return plain();
    }
    // Samples are stamped k * period: a last sample 1e-9 of a step past a tick is on it.
    let slack = 1e-9;
    let mut step = 10f64.powf((span / (MAX_TIME_TICKS - 1) as f64).log10().floor());
    for _ in 0..8 {
        for factor in [1.0, 2.0, 5.0] {
            let s = step * factor;
            let first = (lo / s + slack).floor();
            let last = (hi / s - slack).ceil();
            if last - first + 1.0 <= MAX_TIME_TICKS as f64 {
                let range = (first * s, last * s);
                if !(range.0.is_finite() && range.1.is_finite() && range.0 < range.1) {
                    return plain();
                }
                // At most MAX_TIME_TICKS of them, so the conversion is exact.
                let (first, last) = (first as i64, last as i64);
                let ticks = (first..=last).map(|k| k as f64 * s).collect();
                let light_ticks = (first..last).map(|k| (k as f64 + 0.5) * s).collect();
                return TimeAxis {
                    range,
                    ticks,
                    light_ticks,
                };
            }
        }
        step *= 10.0;
    }
    plain()
}

/// A logarithmic value axis, drawn as `log10(value)` on a linear axis between two
/// whole decades. Values below the floor (exact zeros among them) are drawn on
/// the floor, and values above the top on the top, so that none is lost or drawn
/// outside the frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct LogAxis {
    /// The axis starts at `10^floor_decade` ...
    pub(super) floor_decade: i32,
    /// ... and ends at `10^top_decade`, above every value drawn.
    pub(super) top_decade: i32,
}

/// The widest a [`LogAxis`] gets, in decades; smaller values are drawn on its floor.
pub(super) const MAX_LOG_DECADES: i32 = 20;

/// Decades of an axis with no positive value at all (every value 0): 1e-16 to 1,
/// machine precision to unity, with the zeros on the floor.
const ALL_ZERO_DECADES: (i32, i32) = (-16, 0);

/// f64's normal range, in decades: the axis stays inside it.
const F64_DECADES: (i32, i32) = (-307, 308);

impl LogAxis {
    /// The axis for `values` (non-finite ones ignored): from the decade of the
    /// smallest positive value (one decade lower when some values are 0 or negative,
    /// so that the clipped ones stand apart from the data) to the decade above the
    /// largest, at most [`MAX_LOG_DECADES`] wide, always at least one decade.
    pub(super) fn of(values: impl Iterator<Item = f64>) -> Self {
        let mut smallest = f64::INFINITY;
        let mut largest: f64 = 0.0;
        let mut clipped = false;
        for v in values.filter(|v| v.is_finite()) {
            if v > 0.0 {
                smallest = smallest.min(v);
                largest = largest.max(v);
            } else {
                clipped = true;
            }
        }
        if largest <= 0.0 {
            return Self {
                floor_decade: ALL_ZERO_DECADES.0,
                top_decade: ALL_ZERO_DECADES.1,
            };
        }
        let decade = |v: f64| v.log10().floor().clamp(-400.0, 400.0) as i32;
        let top = (decade(largest) + 1).clamp(F64_DECADES.0 + 1, F64_DECADES.1);
        let floor = (decade(smallest) - i32::from(clipped))
            .max(top - MAX_LOG_DECADES)
            .clamp(F64_DECADES.0, top - 1);
        Self {
            floor_decade: floor,
            top_decade: top,
        }
    }

    /// The axis range in log10 units.
    pub(super) fn range(&self) -> (f64, f64) {
        (f64::from(self.floor_decade), f64::from(self.top_decade))
    }

    /// Whether `value` is drawn on the floor rather than where it is: 0, negative,
    /// or below the floor. (In log10 units, so that a value exactly on the floor
    /// decade is not taken for one below it by a rounding of `10^floor`.)
    pub(super) fn is_clipped(&self, value: f64) -> bool {
        value.is_finite() && (value <= 0.0 || value.log10() < f64::from(self.floor_decade))
    }

    /// Where `value` is drawn, in log10 units: clipped to the axis; NaN (a gap in
    /// the line) if it is not finite.
    pub(super) fn position(&self, value: f64) -> f64 {
        if !value.is_finite() {
            return f64::NAN;
        }
        let (floor, top) = self.range();
        if value <= 0.0 {
            return floor;
        }
        value.log10().clamp(floor, top)
    }

    /// The labelled ticks, log10 units: whole decades, every one when at most
    /// `max_ticks` fit, else every second, fifth or tenth one.
    pub(super) fn ticks(&self, max_ticks: usize) -> Vec<f64> {
        let span = self.top_decade - self.floor_decade;
        let max_ticks = max_ticks.max(2) as i32;
        let step = [1, 2, 5, 10, 20, 50, 100]
            .into_iter()
            .find(|step| span / step < max_ticks)
            .unwrap_or(span.max(1));
        (self.floor_decade..=self.top_decade)
            .filter(|d| d.rem_euclid(step) == 0)
            .map(f64::from)
            .collect()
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

    #[test]
    fn time_axes_end_on_a_tick_at_the_runs_end() {
        // A 10 s run at 1 kHz: samples 0 to 9.999 s, the run ends at 10 s.
        let samples = || (0..10_000).map(|k| k as f64 * 1e-3);
        for end in [Some(10.0), None] {
            let axis = time_axis(samples(), end);
            assert_eq!(axis.range, (0.0, 10.0), "{end:?}");
            assert_eq!(axis.ticks.first(), Some(&0.0));
            assert_eq!(axis.ticks.last(), Some(&10.0), "{end:?}: {:?}", axis.ticks);
            assert_eq!(axis.ticks.len(), 11);
            assert_eq!(axis.light_ticks.len(), 10);
        }
        // A 10 ms run: the samples alone stop at 9 ms, on a 1 ms tick; the end says 10.
        let short = || (0..10).map(|k| k as f64 * 1e-3);
        let axis = time_axis(short(), Some(0.01));
        let last = axis.ticks.last().copied().unwrap_or(f64::NAN);
        assert!((last - 0.01).abs() < 1e-12, "{:?}", axis.ticks);
        assert!(axis.range.1 >= 0.01 - 1e-12);
        // An early end at 4.2 s: the axis ends on the first tick after it.
        let axis = time_axis((0..4200).map(|k| k as f64 * 1e-3), Some(4.2));
        assert!(
            axis.range.1 >= 4.2 && axis.range.1 < 5.0,
            "{:?}",
            axis.range
        );
        assert!(axis.ticks.len() <= MAX_TIME_TICKS);
        assert!(axis.ticks.windows(2).all(|w| w[0] < w[1]));
        for times in [vec![], vec![f64::NAN], vec![3.0], vec![-f64::MAX, f64::MAX]] {
            let axis = time_axis(times.iter().copied(), None);
            let (a, b) = axis.range;
            assert!(
                a.is_finite() && b.is_finite() && a < b,
                "{times:?}: {a} {b}"
            );
            assert!(axis.ticks.iter().all(|t| (a..=b).contains(t)), "{times:?}");
        }
    }

    #[test]
    fn log_axes_put_zeros_on_their_floor() {
        // Estimation errors with exact zeros: one decade below the smallest positive.
        let axis = LogAxis::of([0.0, 2e-16, 3e-3, f64::NAN].into_iter());
        assert_eq!(
            axis,
            LogAxis {
                floor_decade: -17,
                top_decade: -2
            }
        );
        assert_eq!(axis.position(0.0), -17.0);
        assert!(axis.is_clipped(0.0) && !axis.is_clipped(2e-16));
        assert!((axis.position(3e-3) - 3e-3f64.log10()).abs() < 1e-12);
        assert!(axis.position(f64::NAN).is_nan(), "a gap, not a point");
        // Without zeros the floor is the smallest value's decade.
        let axis = LogAxis::of([2e-16, 3e-3].into_iter());
        assert_eq!(axis.floor_decade, -16);
        // All zero (or nothing): a fixed axis, the zeros on its floor.
        for values in [vec![0.0; 5], vec![], vec![f64::NAN, -0.0]] {
            let axis = LogAxis::of(values.into_iter());
            assert_eq!((axis.floor_decade, axis.top_decade), ALL_ZERO_DECADES);
            assert_eq!(axis.position(0.0), f64::from(ALL_ZERO_DECADES.0));
        }
        // At most MAX_LOG_DECADES wide; whatever is smaller is clipped.
        let axis = LogAxis::of([1e-300, 1.0].into_iter());
        assert_eq!(axis.top_decade - axis.floor_decade, MAX_LOG_DECADES);
        assert!(axis.is_clipped(1e-300));
        for values in [[f64::MAX, 1.0], [f64::MIN_POSITIVE / 1e10, 1e-310]] {
            let axis = LogAxis::of(values.into_iter());
            let (floor, top) = axis.range();
            assert!(floor < top, "{values:?}");
            assert!(
                10f64.powf(floor) > 0.0 && 10f64.powf(top).is_finite(),
                "{values:?}"
            );
            assert!(values
                .iter()
                .all(|&v| (floor..=top).contains(&axis.position(v))));
        }
        // Ticks: whole decades, thinned out to fit.
        let axis = LogAxis {
            floor_decade: -17,
            top_decade: -2,
        };
        let ticks = axis.ticks(8);
        assert!(ticks.len() <= 8 && ticks.len() >= 4, "{ticks:?}");
        assert!(ticks
            .iter()
            .all(|t| t.fract() == 0.0 && (-17.0..=-2.0).contains(t)));
        assert_eq!(
            LogAxis::of([5.0, 500.0].into_iter()).ticks(8),
            vec![0.0, 1.0, 2.0, 3.0]
        );
    }
}
