//! OpenCV's default image border, `BORDER_REFLECT_101` (`gfedcb|abcdefgh|gfedcba`), the one
//! rule CLAHE's padding, the corner response, the pyramid and LK's border gathers share.

/// Index `i` mapped into `0..len` as OpenCV's `borderInterpolate` with `BORDER_REFLECT_101`,
/// for any offset (repeated reflection). `len` 0 or 1 gives 0.
pub(crate) fn reflect101(mut i: isize, len: usize) -> usize {
    let n = len as isize;
    if n <= 1 {
        return 0;
    }
    // A loop rather than a remainder: callers are within a window of the edge, where one or
    // two reflections are cheaper than a division.
    while i < 0 || i >= n {
        i = if i < 0 { -i } else { 2 * n - 2 - i };
    }
    i as usize
}

#[cfg(test)]
mod tests {
    use super::reflect101;

    #[test]
    fn reflect101_mirrors_without_repeating_the_edge() {
        let got: Vec<usize> = (-4..9).map(|i| reflect101(i, 4)).collect();
        assert_eq!(got, [2, 3, 2, 1, 0, 1, 2, 3, 2, 1, 0, 1, 2]);
        assert_eq!(reflect101(-3, 1), 0);
        assert_eq!(reflect101(5, 2), 1);
        assert_eq!(reflect101(7, 0), 0);
        // Far outside: repeated reflection, period 2 (len - 1).
        for i in -40..40 {
            assert_eq!(reflect101(i, 5), reflect101(i.rem_euclid(8), 5));
        }
    }
}
