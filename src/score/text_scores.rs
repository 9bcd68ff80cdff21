//! Score files as text: one score a line, blank lines skipped, ASCII whitespace around a value
//! ignored, each value parsed as float64 and rounded once to float32, as
//! `np.loadtxt(...).astype(np.float32)` reads them. A value finite in float64 but not in float32
//! (1e39) is refused as a non-finite `.bin` score is.
//!
//! Most score files are plain decimals (`0.4427855`, `-1.25`: how Python and NumPy print a
//! float32 or a `%.6f`), and reading them one number at a time through a general parser cost
//! as much as the rest of `score` together. A run of such lines is read sixteen bytes at a
//! time instead ([`plain`]); any other line (an exponent, CR, padding, a blank, an error) is
//! read by the general parser, and the plain run resumes after it.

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

/// Plain lines: `-?[0-9]*\.?[0-9]*` with at least one digit and at most 15 bytes before the
/// newline. Their digits, at most 15, make an integer m < 10^15 < 2^53 and the digits after
/// the point a power 10^f ≤ 10^15, both exact in float64, so m / 10^f, one correctly rounded
/// division, is the correctly rounded float64 of the decimal (Clinger's fast path): the value
/// the general parser returns, to the bit.
mod plain {
    /// Reads the plain lines at the start of `bytes` into `out` while at least 16 bytes remain;
    /// returns how many lines it read and the bytes they took.
    pub fn read_run(bytes: &[u8], out: &mut Vec<f32>) -> (usize, usize) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("ssse3") {
            // SAFETY: the CPU has SSSE3, checked just above.
            return unsafe { read_run_ssse3(bytes, out) };
        }
        let _ = (bytes, out);
        (0, 0)
    }

    /// 10^f for the digits after the point.
    const POW10: [f64; 16] = [
        1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
    ];

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "ssse3")]
    unsafe fn read_run_ssse3(bytes: &[u8], out: &mut Vec<f32>) -> (usize, usize) {
        use std::arch::x86_64::*;
        let (mut p, mut lines) = (0, 0);
        let lane = _mm_setr_epi8(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
        let tens = _mm_setr_epi8(10, 1, 10, 1, 10, 1, 10, 1, 10, 1, 10, 1, 10, 1, 10, 1);
        let hundreds = _mm_setr_epi16(100, 1, 100, 1, 100, 1, 100, 1);
        let ten_thousands = _mm_setr_epi16(10000, 1, 10000, 1, 10000, 1, 10000, 1);
        while p + 16 <= bytes.len() {
            // SAFETY: bytes p..p + 16 are in the slice.
            let v = unsafe { _mm_loadu_si128(bytes.as_ptr().add(p).cast()) };
            let is = |b: u8| _mm_movemask_epi8(_mm_cmpeq_epi8(v, _mm_set1_epi8(b as i8))) as u32;
            let len = is(b'\n').trailing_zeros();
            if len >= 16 {
                break;
            }
            let in_line = (1u32 << len) - 1;
            let digit_values = _mm_sub_epi8(v, _mm_set1_epi8(b'0' as i8));
            let digits = _mm_movemask_epi8(_mm_cmpeq_epi8(
                _mm_min_epu8(digit_values, _mm_set1_epi8(9)),
                digit_values,
            )) as u32
                & in_line;
            let point = is(b'.') & in_line;
            let sign = is(b'-') & 1;
            if (digits | point | sign) != in_line || point & point.wrapping_sub(1) != 0 {
                break;
            }
            // Every other byte of the line is a digit.
            let n = len - sign - u32::from(point != 0);
            if n == 0 {
                break;
            }
            let whole = if point == 0 {
                n
            } else {
                point.trailing_zeros() - sign
            };
            // Lane k of the 16 right-aligned digits takes digit j = k - (16 - n): byte
            // sign + j, one further on after the point; lanes before the first digit read 0.
            let j = _mm_add_epi8(lane, _mm_set1_epi8(n as i8 - 16));
            let past_point = _mm_cmpgt_epi8(j, _mm_set1_epi8(whole as i8 - 1));
            let from = _mm_sub_epi8(_mm_add_epi8(j, _mm_set1_epi8(sign as i8)), past_point);
            let from = _mm_or_si128(from, _mm_cmpgt_epi8(_mm_setzero_si128(), j));
            let aligned = _mm_shuffle_epi8(digit_values, from);
            // Pairs, fours, eights of digits as numbers.
            let pairs = _mm_maddubs_epi16(aligned, tens);
            let fours = _mm_madd_epi16(pairs, hundreds);
            let eights = _mm_madd_epi16(_mm_packs_epi32(fours, fours), ten_thousands);
            let high = _mm_cvtsi128_si32(eights) as u32 as u64;
            let low = _mm_cvtsi128_si32(_mm_srli_si128::<4>(eights)) as u32 as u64;
            let x = (high * 100_000_000 + low) as f64 / POW10[(n - whole) as usize];
            out.push((if sign == 1 { -x } else { x }) as f32);
            p += len as usize + 1;
            lines += 1;
        }
        (lines, p)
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
        let text = lines.join("\n");
        let got = read_both(text.as_bytes()).unwrap();
        assert_eq!(got.len(), lines.len());
        for (line, x) in lines.iter().zip(&got) {
            let want = line.parse::<f64>().unwrap() as f32;
            assert_eq!(x.to_bits(), want.to_bits(), "{line}");
        }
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
        let mut text: String = (0..1000).map(|k| format!("-{k}.5\n")).collect();
        text.push_str("1e39\n");
        let e = read_both(text.as_bytes()).unwrap_err().to_string();
        assert!(
            e.contains("line 1001: score \"1e39\" is not finite as float32"),
            "{e}"
        );
        for bad in ["-", ".", "-.", "1.2.3", "1-2", "0x10"] {
            // Lines after it, so that it is read where a plain run could take it.
            let text = format!("{}{bad}\n{}", "0.25\n".repeat(10), "0.5\n".repeat(10));
            let e = read_both(text.as_bytes()).unwrap_err().to_string();
            assert!(e.contains("line 11:"), "{bad}: {e}");
        }
    }
}
