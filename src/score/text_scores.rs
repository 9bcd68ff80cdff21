//! Score files as text: one score a line, blank lines skipped, ASCII whitespace around a value
//! ignored, each value parsed as float64 and rounded once to float32, as
//! `np.loadtxt(...).astype(np.float32)` reads them. A value finite in float64 but not in float32
//! (1e39) is refused as a non-finite `.bin` score is.
//!
//! Most score files are plain decimals (`0.4427855`, `-1.25`: how Python and NumPy print a
//! float32 or a `%.6f`) or `np.savetxt`'s default `%.18e`, and reading them one number at a
//! time through a general parser cost as much as the rest of `score` together. Runs of such
//! lines are read sixteen or thirty-two bytes at a time instead ([`plain`]); any other line
//! (CR, padding, a blank, a value beyond float32's normal range, an error) is read by the
//! general parser, and the run resumes after it.

use std::path::Path;

use crate::error::{Error, Result};

/// Appends the scores of the text `bytes` (of the file at `path`) to `out`.
pub fn parse(path: &Path, bytes: &[u8], out: &mut Vec<f32>) -> Result<()> {
    parse_with(path, bytes, out, plain::read_run)
}

/// [`parse`] with the plain-line reader given, so tests can read a file both ways.
fn parse_with(
    path: &Path,
    bytes: &[u8],
    out: &mut Vec<f32>,
    plain_run: fn(&[u8], &mut Vec<f32>) -> (usize, usize),
) -> Result<()> {
    let mut rest = bytes;
    let mut no = 1;
    loop {
        let (lines, used) = plain_run(rest, out);
        no += lines;
        rest = &rest[used..];
        match read_line(path, no, rest)? {
            Line::End => return Ok(()),
            Line::Blank(used) => rest = &rest[used..],
            Line::Value(x, used) => {
                out.push(x);
                rest = &rest[used..];
            }
        }
        no += 1;
    }
}

/// The first line of a text, as the general parser reads it; `usize` is the bytes it takes,
/// its newline included.
enum Line {
    /// Nothing but blanks to the end of the file.
    End,
    Blank(usize),
    Value(f32, usize),
}

/// Line `no`, at the start of `rest`: the value is parsed where it lies and the line's end
/// found after it, so the bytes are read once; a line that does not hold one finite number is
/// read again on its own, for the error.
fn read_line(path: &Path, no: usize, rest: &[u8]) -> Result<Line> {
    let blank = |b: u8| b != b'\n' && b.is_ascii_whitespace();
    let i = rest.iter().position(|&b| !blank(b)).unwrap_or(rest.len());
    let Some(&first) = rest.get(i) else {
        return Ok(Line::End);
    };
    if first == b'\n' {
        return Ok(Line::Blank(i + 1));
    }
    let value = lexical_core::parse_partial::<f64>(&rest[i..])
        .ok()
        .and_then(|(x, n)| {
            let j = i + n;
            let end = j + rest[j..]
                .iter()
                .position(|&b| !blank(b))
                .unwrap_or(rest.len() - j);
            ((x as f32).is_finite() && rest.get(end).is_none_or(|&b| b == b'\n'))
                .then_some((x, end))
        });
    let (x, end) = match value {
        Some(v) => v,
        None => {
            let end = memchr::memchr(b'\n', rest).unwrap_or(rest.len());
            (score_of_line(path, no, rest[..end].trim_ascii())?, end)
        }
    };
    Ok(Line::Value(x as f32, (end + 1).min(rest.len())))
}

/// The score on line `no` (its text trimmed), or why it is none.
fn score_of_line(path: &Path, no: usize, t: &[u8]) -> Result<f64> {
    let shown = || String::from_utf8_lossy(t).into_owned();
    let x: f64 = match lexical_core::parse(t) {
        Ok(x) => x,
        Err(_) => {
            let lower = shown().to_ascii_lowercase();
            let special = ["nan", "inf", "infinity"]
                .iter()
                .any(|s| lower.trim_start_matches(['+', '-']) == *s);
            let why = if special {
                "is not finite"
            } else {
                "is not a number"
            };
            return Err(Error::invalid(
                path,
                format!("line {no}: score {:?} {why}", shown()),
            ));
        }
    };
    if !x.is_finite() {
        return Err(Error::invalid(
            path,
            format!("line {no}: score {:?} is not finite", shown()),
        ));
    }
    // Read as float32, as the .bin and .npy scores are (and the STU script casts them).
    if !(x as f32).is_finite() {
        return Err(Error::invalid(
            path,
            format!("line {no}: score {:?} is not finite as float32", shown()),
        ));
    }
    Ok(x)
}

/// Lines read without the general parser, sixteen or thirty-two bytes at a time.
///
/// Plain lines: `-?[0-9]*\.?[0-9]*` with at least one digit and at most 15 bytes before the
/// newline. Their digits, at most 15, make an integer m < 10^15 < 2^53 and the digits after
/// the point a power 10^f ≤ 10^15, both exact in float64, so m / 10^f, one correctly rounded
/// division, is the correctly rounded float64 of the decimal (Clinger's fast path): the value
/// the general parser returns, to the bit.
///
/// Scientific and long lines (`np.savetxt`'s `%.18e`: `-4.427855014801025391e-01`): a
/// mantissa `-?[0-9]*\.?[0-9]*` of 1 to 19 digits, optionally an exponent (`e` or `E`, an
/// optional sign, 1 to 3 digits), at most 31 bytes before the newline, with the value between 10^-37 and 10^38 (well
/// inside float32's normal range) or 0. Only the float32 of the correctly rounded float64 is
/// kept, and [`scientific_f32`] finds it without the float64 itself.
mod plain {
    // Off x86-64 every line takes the general parser, and the tables here go unused.
    #![cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]

    /// Reads the plain lines at the start of `bytes` into `out`, while at least 32 bytes remain
    /// (16 for plain lines); returns how many lines it read and the bytes they took.
    pub fn read_run(bytes: &[u8], out: &mut Vec<f32>) -> (usize, usize) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("ssse3") {
            // SAFETY: the CPU has SSSE3, checked just above.
            return unsafe { read_run_ssse3(bytes, out) };
        }
        let _ = (bytes, out);
        (0, 0)
    }

    /// 10^k, k = -37 ..= 37, each the float64 nearest it (10^0 ..= 10^22 exactly).
    const POW10_NEAREST: [f64; 75] = [
        1e-37, 1e-36, 1e-35, 1e-34, 1e-33, 1e-32, 1e-31, 1e-30, 1e-29, 1e-28, 1e-27, 1e-26, 1e-25,
        1e-24, 1e-23, 1e-22, 1e-21, 1e-20, 1e-19, 1e-18, 1e-17, 1e-16, 1e-15, 1e-14, 1e-13, 1e-12,
        1e-11, 1e-10, 1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1e0, 1e1, 1e2, 1e3,
        1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19,
        1e20, 1e21, 1e22, 1e23, 1e24, 1e25, 1e26, 1e27, 1e28, 1e29, 1e30, 1e31, 1e32, 1e33, 1e34,
        1e35, 1e36, 1e37,
    ];

    /// The float32 that m · 10^e, correctly rounded to float64, rounds to, for m < 10^19 and
    /// 10^-37 ≤ m · 10^e < 10^38 (or m = 0); None where this cannot tell it. The product of m
    /// and 10^e, each rounded to float64, rounded again, errs by less than 3 · 2^-53 of the
    /// value: within 3 float64 ulps of the correctly rounded float64. Both round to the same
    /// float32 unless a float32 halfway point lies between or on them, that is a float64 whose
    /// 29 bits below float32's precision are 2^28 (no such point is near a power of two, where
    /// the ulp changes). Within 16 ulps of one, None: the general parser decides.
    #[inline(always)]
    pub(super) fn scientific_f32(m: u64, e: i32) -> Option<f32> {
        const BELOW_F32: u64 = (1 << 29) - 1;
        const HALFWAY: u64 = 1 << 28;
        let y = m as f64 * POW10_NEAREST[(e + 37) as usize];
        ((y.to_bits() & BELOW_F32).abs_diff(HALFWAY) > 16).then_some(y as f32)
    }

    /// 10^f as an integer, f ≤ 19.
    const POW10_U64: [u64; 20] = {
        let mut t = [1u64; 20];
        let mut k = 1;
        while k < 20 {
            t[k] = t[k - 1] * 10;
            k += 1;
        }
        t
    };

    #[cfg(target_arch = "x86_64")]
    use std::arch::x86_64::*;

    /// Sixteen digit values, most significant first, as a number.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "ssse3")]
    #[inline]
    unsafe fn number(aligned: __m128i) -> u64 {
        let tens = _mm_setr_epi8(10, 1, 10, 1, 10, 1, 10, 1, 10, 1, 10, 1, 10, 1, 10, 1);
        let pairs = _mm_maddubs_epi16(aligned, tens);
        let fours = _mm_madd_epi16(pairs, _mm_setr_epi16(100, 1, 100, 1, 100, 1, 100, 1));
        let ten_thousands = _mm_setr_epi16(10000, 1, 10000, 1, 10000, 1, 10000, 1);
        let eights = _mm_madd_epi16(_mm_packs_epi32(fours, fours), ten_thousands);
        let high = _mm_cvtsi128_si32(eights) as u32 as u64;
        let low = _mm_cvtsi128_si32(_mm_srli_si128::<4>(eights)) as u32 as u64;
        high * 100_000_000 + low
    }

    /// The bytes of `v` that are ASCII digits, as bits.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "ssse3")]
    #[inline]
    unsafe fn digit_bits(v: __m128i) -> u32 {
        let d = _mm_sub_epi8(v, _mm_set1_epi8(b'0' as i8));
        _mm_movemask_epi8(_mm_cmpeq_epi8(_mm_min_epu8(d, _mm_set1_epi8(9)), d)) as u32
    }

    /// The number the `count` ≤ 19 digits of `bytes` ending at `end` make.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "ssse3")]
    #[inline]
    unsafe fn digits_before(bytes: &[u8], end: usize, count: u32) -> u64 {
        let scalar = |digits: &[u8]| digits.iter().fold(0, |m, &b| 10 * m + u64::from(b - b'0'));
        if end < 16 {
            return scalar(&bytes[end - count as usize..end]);
        }
        let last = count.min(16);
        // SAFETY: bytes end - 16..end are in the slice.
        let v = unsafe { _mm_loadu_si128(bytes.as_ptr().add(end - 16).cast()) };
        let lane = _mm_setr_epi8(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
        let keep = _mm_cmpgt_epi8(lane, _mm_set1_epi8(15 - last as i8));
        let values = _mm_and_si128(_mm_sub_epi8(v, _mm_set1_epi8(b'0' as i8)), keep);
        let first = scalar(&bytes[end - count as usize..end - last as usize]);
        first * POW10_U64[16] + number(values)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "ssse3")]
    unsafe fn read_run_ssse3(bytes: &[u8], out: &mut Vec<f32>) -> (usize, usize) {
        let (mut p, mut lines) = (0, 0);
        while p + 16 <= bytes.len() {
            // SAFETY: bytes p..p + 16 are in the slice.
            let v = unsafe { _mm_loadu_si128(bytes.as_ptr().add(p).cast()) };
            let line = match plain_line(v) {
                Some(line) => Some(line),
                None if p + 32 <= bytes.len() => scientific_line(bytes, p, v),
                None => None,
            };
            let Some((x, len)) = line else {
                break;
            };
            out.push(x);
            p += len as usize + 1;
            lines += 1;
        }
        (lines, p)
    }

    /// The bytes of `v` equal to `b`, as bits.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "ssse3")]
    #[inline]
    unsafe fn bits_of(v: __m128i, b: u8) -> u32 {
        _mm_movemask_epi8(_mm_cmpeq_epi8(v, _mm_set1_epi8(b as i8))) as u32
    }

    /// The shuffle that right-aligns the `n` digits of a plain line, `whole` of them before its
    /// point, after `sign` bytes of minus: lane k takes digit j = k - (16 - n), at byte sign + j,
    /// one further on after the point; a lane before the first digit reads 0 (its index has
    /// the high bit set). Indexed `[sign][n][whole]` (n <= 15, whole <= n).
    const ALIGN_DIGITS: [[[[u8; 16]; 16]; 16]; 2] = {
        let mut t = [[[[0u8; 16]; 16]; 16]; 2];
        let mut sign = 0;
        while sign < 2 {
            let mut n = 0;
            while n < 16 {
                let mut whole = 0;
                while whole <= n {
                    let mut k = 0;
                    while k < 16 {
                        let j = k as i32 - (16 - n as i32);
                        t[sign][n][whole][k] = if j < 0 {
                            0x80
                        } else {
                            (sign as i32 + j + (j >= whole as i32) as i32) as u8
                        };
                        k += 1;
                    }
                    whole += 1;
                }
                n += 1;
            }
            sign += 1;
        }
        t
    };

    /// The value and length of the plain line at the start of `v`, if it is one.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "ssse3")]
    #[inline]
    unsafe fn plain_line(v: __m128i) -> Option<(f32, u32)> {
        let len = bits_of(v, b'\n').trailing_zeros();
        if len >= 16 {
            return None;
        }
        let in_line = (1u32 << len) - 1;
        let digits = digit_bits(v) & in_line;
        let point = bits_of(v, b'.') & in_line;
        let sign = bits_of(v, b'-') & 1;
        if (digits | point | sign) != in_line || point & point.wrapping_sub(1) != 0 {
            return None;
        }
        // Every other byte of the line is a digit.
        let n = len - sign - u32::from(point != 0);
        if n == 0 {
            return None;
        }
        let whole = if point == 0 {
            n
        } else {
            point.trailing_zeros() - sign
        };
        let from = &ALIGN_DIGITS[sign as usize][n as usize][whole as usize];
        // SAFETY: a table row is 16 bytes.
        let from = unsafe { _mm_loadu_si128(from.as_ptr().cast()) };
        let digit_values = _mm_sub_epi8(v, _mm_set1_epi8(b'0' as i8));
        let m = number(_mm_shuffle_epi8(digit_values, from));
        // m < 10^15 < 2^63: the signed conversion is exact and one instruction.
        let x = (m as i64) as f64 / POW10_NEAREST[37 + (n - whole) as usize];
        Some(((if sign == 1 { -x } else { x }) as f32, len))
    }

    /// The value and length of the scientific or long line at `bytes[p..]`, whose first 16
    /// bytes are `v` (bytes p..p + 32 are in the slice), if it is one.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "ssse3")]
    #[inline]
    unsafe fn scientific_line(bytes: &[u8], p: usize, v: __m128i) -> Option<(f32, u32)> {
        // SAFETY: bytes p + 16..p + 32 are in the slice.
        let w = unsafe { _mm_loadu_si128(bytes.as_ptr().add(p + 16).cast()) };
        let is = |b: u8| bits_of(v, b) | bits_of(w, b) << 16;
        let len = is(b'\n').trailing_zeros();
        if len >= 32 {
            return None;
        }
        let in_line = (1u32 << len) - 1;
        let digits = (digit_bits(v) | digit_bits(w) << 16) & in_line;
        let mark = (is(b'e') | is(b'E')) & in_line;
        let mantissa_len = if mark == 0 {
            len
        } else {
            mark.trailing_zeros()
        };
        let in_mantissa = (1u32 << mantissa_len) - 1;
        let point = is(b'.') & in_mantissa;
        let sign = is(b'-') & 1;
        if (digits | point | sign) & in_mantissa != in_mantissa
            || point & point.wrapping_sub(1) != 0
        {
            return None;
        }
        let point_at = if point == 0 {
            mantissa_len
        } else {
            point.trailing_zeros()
        };
        let whole = point_at - sign;
        let fraction = mantissa_len - point_at - u32::from(point != 0);
        if whole + fraction == 0 || whole + fraction > 19 {
            return None;
        }
        let mut exponent = 0i32;
        if mark != 0 {
            let mut at = mantissa_len + 1;
            let negative = is(b'-') >> at & 1 == 1;
            at += u32::from(negative || is(b'+') >> at & 1 == 1);
            let in_exponent = in_line & !((1u32 << at) - 1);
            if !(1..=3).contains(&(len - at)) || digits & in_exponent != in_exponent {
                return None;
            }
            for &b in &bytes[p + at as usize..p + len as usize] {
                exponent = 10 * exponent + i32::from(b - b'0');
            }
            if negative {
                exponent = -exponent;
            }
        }
        let e = exponent - fraction as i32;
        let m = digits_before(bytes, p + point_at as usize, whole) * POW10_U64[fraction as usize]
            + digits_before(bytes, p + mantissa_len as usize, fraction);
        // 10^-37 ≤ m · 10^e < 10^38: m has at most whole + fraction digits, and at least one
        // unless it is 0.
        if m != 0 && (e < -37 || e + (whole + fraction) as i32 > 38) {
            return None;
        }
        let x = scientific_f32(m, e.clamp(-37, 37))?;
        Some((if sign == 1 { -x } else { x }, len))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn general_only(_: &[u8], _: &mut Vec<f32>) -> (usize, usize) {
        (0, 0)
    }

    /// `text` read with and without plain runs; both must agree to the bit.
    fn read_both(text: &[u8]) -> Result<Vec<f32>> {
        let path = Path::new("s.txt");
        let (mut a, mut b) = (Vec::new(), Vec::new());
        let fast = parse(path, text, &mut a);
        let general = parse_with(path, text, &mut b, general_only);
        match (&fast, &general) {
            (Ok(()), Ok(())) => {
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&a), bits(&b));
            }
            (Err(x), Err(y)) => assert_eq!(x.to_string(), y.to_string()),
            _ => panic!("{fast:?} against {general:?}"),
        }
        fast.map(|()| a)
    }

    /// `lines`, one file, read both ways, as the standard library reads each line.
    fn reads_as_the_standard_library(lines: &[String]) {
        let text = lines.join("\n");
        let got = read_both(text.as_bytes()).unwrap();
        assert_eq!(got.len(), lines.len());
        for (line, x) in lines.iter().zip(&got) {
            let want = line.parse::<f64>().unwrap() as f32;
            assert_eq!(x.to_bits(), want.to_bits(), "{line}");
        }
    }

    /// A decimal of the shapes methods write, and some they don't: a sign, 0-9 whole digits,
    /// a point or none, 0-9 after it.
    fn decimal(rng: &mut impl Rng) -> String {
        let mut s = String::new();
        if rng.random_bool(0.2) {
            s.push('-');
        }
        let digit = |rng: &mut _| char::from(b'0' + Rng::random_range(rng, 0..10u8));
        for _ in 0..rng.random_range(0..10) {
            s.push(digit(rng));
        }
        if rng.random_bool(0.8) {
            s.push('.');
        }
        for _ in 0..rng.random_range(0..10) {
            s.push(digit(rng));
        }
        s
    }

    #[test]
    fn plain_decimals_read_as_the_standard_library_reads_them() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut lines: Vec<String> = (0..200_000).map(|_| decimal(&mut rng)).collect();
        // Decimals a float32 prints, and the edges of the plain shape: 15 digits (the most a
        // plain line holds), 16 (read by the general parser), a bare point or sign (errors, so
        // kept out of this file).
        lines.extend((0..20_000).map(|_| format!("{}", rng.random::<f32>())));
        lines.extend(
            [
                "999999999999999",
                "-99999999.9999999",
                "9999999999999999",
                ".5",
                "5.",
                "-.5",
            ]
            .map(String::from),
        );
        lines.extend(["-0", "0.000000000000001", "123456789012.345"].map(String::from));
        // Float32 halfway points, where a quotient a float64 ulp off rounds the other way:
        // 2^24 + 1 and 2^25 + 2, integers and halves between 2^23 and 2^24 (float32's step
        // there is 1), quarters between 2^22 and 2^23 (its step 1/2).
        lines.extend(["16777217", "16777217.0", "-16777217.00", "33554434.000"].map(String::from));
        for _ in 0..20_000 {
            let zeros = "0".repeat(rng.random_range(0..6));
            lines.push(format!(
                "{}.5{zeros}",
                rng.random_range((1 << 23)..(1 << 24))
            ));
            let quarter = [25, 75][rng.random_range(0..2)];
            lines.push(format!(
                "{}.{quarter}{zeros}",
                rng.random_range((1 << 22)..(1 << 23))
            ));
        }
        lines.retain(|l| l.bytes().any(|b| b.is_ascii_digit()));
        reads_as_the_standard_library(&lines);
    }

    /// `x` as C's and NumPy's `%.{digits}e` print it (`np.savetxt`'s default is 18).
    fn numpy_e(x: f64, digits: usize) -> String {
        let rust = format!("{x:.digits$e}");
        let (mantissa, exponent) = rust.split_once('e').unwrap();
        let exponent: i32 = exponent.parse().unwrap();
        let sign = if exponent < 0 { '-' } else { '+' };
        format!("{mantissa}e{sign}{:02}", exponent.abs())
    }

    #[test]
    fn scientific_and_long_decimals_read_as_the_standard_library_reads_them() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut lines = Vec::new();
        for _ in 0..20_000 {
            let x = rng.random::<f32>() * [1.0, -1.0][rng.random_range(0..2)];
            lines.push(numpy_e(f64::from(x), 18));
            lines.push(format!("{:.17}", x));
            let magnitude = 10f64.powi(rng.random_range(-36..37));
            lines.push(numpy_e(
                rng.random::<f64>() * magnitude,
                rng.random_range(0..19),
            ));
            // Float32 halfway points to 19 digits, a float64 ulp or less from the halfway
            // point: where a product off by an ulp would round the other way.
            let y = f32::from_bits(rng.random_range(0x0080_0000..0x7F00_0000));
            let halfway = (f64::from(y) + f64::from(y.next_up())) / 2.0;
            lines.push(numpy_e(halfway, 18));
            lines.push(numpy_e(halfway, 18).replace('e', "E"));
        }
        lines.extend(
            [
                "0.000000000000000000e+00",
                "-0.0e0",
                "8.388609500000000000e+06",
                "1.6777217e7",
                "1e-37",
                "9.99e37",
                "1.5e-100",
                "2.5e-38",
                "3.4e38",
                "5e+000",
                "12345678901234567890e-10",
                "1234567890123456789e-10",
                "99999999999999999999e-10",
                "-98765432109876543210e-5",
                ".5e1",
                "5.e1",
            ]
            .map(String::from),
        );
        // One line short of 32 bytes after the last, so the last lines are read in 32 bytes.
        lines.push("0".repeat(31));
        reads_as_the_standard_library(&lines);
    }

    #[test]
    fn a_line_that_is_no_plain_decimal_is_read_by_the_general_parser_and_the_run_resumes() {
        let mut text = String::new();
        let mut want = Vec::new();
        for k in 0..300 {
            let v = k as f32 * 0.37 - 20.0;
            let line = match k % 10 {
                3 => format!("{:.18e}", v as f64),
                4 => format!("  {v}\t"),
                5 => format!("{v}\r"),
                6 => format!("+{}", v.abs()),
                7 => String::new(),
                _ => format!("{v}"),
            };
            if !line.is_empty() {
                want.push(line.trim().parse::<f64>().unwrap() as f32);
            }
            text.push_str(&line);
            text.push('\n');
        }
        let got = read_both(text.as_bytes()).unwrap();
        assert_eq!(got, want);
    }

    #[test]
    fn text_of_number_characters_reads_the_same_with_plain_runs_as_without() {
        // Lines of the characters a plain line is made of and those next to them: whatever
        // they hold, the two readers agree, value for value or on the error.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let alphabet = b"0123456789.-+e \r";
        let (mut read, mut refused) = (0, 0);
        for _ in 0..3000 {
            let mut text = Vec::new();
            for _ in 0..rng.random_range(1..12) {
                let plain = rng.random_bool(0.7);
                for _ in 0..rng.random_range(0..18) {
                    let b = if plain {
                        b"0123456789.-"[rng.random_range(0..12)]
                    } else {
                        alphabet[rng.random_range(0..alphabet.len())]
                    };
                    text.push(b);
                }
                text.push(b'\n');
            }
            match read_both(&text) {
                Ok(_) => read += 1,
                Err(_) => refused += 1,
            }
        }
        assert!(
            read > 100 && refused > 100,
            "{read} read, {refused} refused"
        );
    }

    #[test]
    fn an_error_after_a_plain_run_names_its_line() {
        let mut text: String = (0..1000).map(|k| format!("0.{k:04}\n")).collect();
        text.push_str("0.5\n\n1.5x\n0.25\n");
        let e = read_both(text.as_bytes()).unwrap_err().to_string();
        assert!(
            e.contains("line 1003: score \"1.5x\" is not a number"),
            "{e}"
        );
        for big in ["1e39", "3.5e+38", "4.000000000000000000e+38"] {
            let mut text: String = (0..1000).map(|k| format!("-{k}.5\n")).collect();
            text.push_str(&format!("{big}\n{}", "0.5\n".repeat(10)));
            let e = read_both(text.as_bytes()).unwrap_err().to_string();
            let want = format!("line 1001: score \"{big}\" is not finite as float32");
            assert!(e.contains(&want), "{e}");
        }
        for bad in ["-", ".", "-.", "1.2.3", "1-2", "0x10"] {
            // Lines after it, so that it is read where a plain run could take it.
            let text = format!("{}{bad}\n{}", "0.25\n".repeat(10), "0.5\n".repeat(10));
            let e = read_both(text.as_bytes()).unwrap_err().to_string();
            assert!(e.contains("line 11:"), "{bad}: {e}");
        }
    }
}
