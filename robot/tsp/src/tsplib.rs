//! Reader for TSPLIB 95 files (Reinelt, "TSPLIB 95"): the ATSP and TSP instances whose known
//! optima check the solver.

use std::path::{Path, PathBuf};

use crate::Matrix;

/// Whether the file declared an asymmetric or a symmetric problem.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Kind {
    Atsp,
    Tsp,
}

/// A parsed instance.
#[derive(Debug, Clone)]
pub struct Instance {
    pub name: String,
    pub kind: Kind,
    pub comment: String,
    pub matrix: Matrix,
}

/// Why a file could not be read; `line` is 1-based.
#[derive(Debug, thiserror::Error)]
pub enum TsplibError {
    #[error("cannot read {path}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("line {line}: {message}")]
    Syntax { line: usize, message: String },
    #[error("missing {0}")]
    Missing(&'static str),
    #[error("unsupported {what}: {value}")]
    Unsupported { what: &'static str, value: String },
    #[error("bad matrix: {0}")]
    Matrix(#[from] crate::Error),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum WeightType {
    Explicit,
    Euc2d,
    Ceil2d,
    Att,
    Geo,
}

/// How the numbers of an explicit `EDGE_WEIGHT_SECTION` are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Full,
    /// Row-wise strictly-upper triangle (equivalently column-wise strictly-lower).
    UpperRow,
    LowerRow,
    UpperDiagRow,
    LowerDiagRow,
}

impl Format {
    fn parse(v: &str) -> Option<Self> {
        Some(match v {
            "FULL_MATRIX" => Self::Full,
            "UPPER_ROW" | "LOWER_COL" => Self::UpperRow,
            "LOWER_ROW" | "UPPER_COL" => Self::LowerRow,
            "UPPER_DIAG_ROW" | "LOWER_DIAG_COL" => Self::UpperDiagRow,
            "LOWER_DIAG_ROW" | "UPPER_DIAG_COL" => Self::LowerDiagRow,
            _ => return None,
        })
    }

    fn count(self, n: usize) -> usize {
        match self {
            Self::Full => n * n,
            Self::UpperRow | Self::LowerRow => n * (n - 1) / 2,
            Self::UpperDiagRow | Self::LowerDiagRow => n * (n + 1) / 2,
        }
    }

    /// The (row, column) pairs in the order the section lists them.
    fn cells(self, n: usize) -> Vec<(usize, usize)> {
        let mut out = Vec::with_capacity(self.count(n));
        for i in 0..n {
            let cols = match self {
                Self::Full => 0..n,
                Self::UpperRow => i + 1..n,
                Self::LowerRow => 0..i,
                Self::UpperDiagRow => i..n,
                Self::LowerDiagRow => 0..i + 1,
            };
            out.extend(cols.map(|j| (i, j)));
        }
        out
    }
}

/// What the line-by-line reader is collecting.
enum Section {
    Header,
    Weights,
    Coords,
    /// A section we do not need (DISPLAY_DATA_SECTION, ...): skipped until the next keyword.
    Skip,
}

/// Largest dimension accepted: a dense matrix beyond this would not fit in memory anyway.
const MAX_DIMENSION: usize = 20_000;

/// Reads and parses a TSPLIB file.
pub fn read(path: &Path) -> Result<Instance, TsplibError> {
    let text = std::fs::read_to_string(path).map_err(|source| TsplibError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse(&text)
}

/// Parses the text of a TSPLIB file.
pub fn parse(text: &str) -> Result<Instance, TsplibError> {
    let mut name = String::new();
    let mut comment = String::new();
    let mut kind = None;
    let mut dim: Option<usize> = None;
    let mut wtype = None;
    let mut format = None;
    let mut weights: Vec<i64> = Vec::new();
    let mut coords: Vec<Option<(f64, f64)>> = Vec::new();
    let mut seen_weights = false;
    let mut seen_coords = false;
    let mut want = 0usize;
    let mut coord_buf: Vec<f64> = Vec::new();
    let mut section = Section::Header;

    for (idx, raw) in text.lines().enumerate() {
        let line_no = idx + 1;
        let line = raw.trim();
        if line.is_empty() {
            continue;
        }
        let syntax = |message: String| TsplibError::Syntax {
            line: line_no,
            message,
        };
        let starts_numeric = line
            .chars()
            .next()
            .is_some_and(|c| c.is_ascii_digit() || c == '-' || c == '+' || c == '.');
        match section {
            Section::Weights if starts_numeric => {
                for tok in line.split_whitespace() {
                    if weights.len() == want {
                        return Err(syntax(format!(
                            "more than the {want} values EDGE_WEIGHT_SECTION should hold"
                        )));
                    }
                    weights.push(parse_weight(tok).map_err(syntax)?);
                }
                if weights.len() == want {
                    section = Section::Header;
                }
                continue;
            }
            Section::Coords if starts_numeric => {
                for tok in line.split_whitespace() {
                    let v: f64 = tok
                        .parse()
                        .map_err(|_| syntax(format!("bad coordinate token {tok:?}")))?;
                    if !v.is_finite() {
                        return Err(syntax(format!("non-finite coordinate {tok:?}")));
                    }
                    coord_buf.push(v);
                    if coord_buf.len() == 3 {
                        let k = coord_buf[0];
                        let n = coords.len();
                        if k.fract() != 0.0 || k < 1.0 || k > n as f64 {
                            return Err(syntax(format!("node index {k} outside 1..={n}")));
                        }
                        let slot = &mut coords[k as usize - 1];
                        if slot.is_some() {
                            return Err(syntax(format!("node {k} listed twice")));
                        }
                        *slot = Some((coord_buf[1], coord_buf[2]));
                        coord_buf.clear();
                        want -= 1;
                    }
                }
                if want == 0 {
                    section = Section::Header;
                }
                continue;
            }
            Section::Skip if starts_numeric => continue,
            Section::Weights => {
                return Err(syntax(format!(
                    "EDGE_WEIGHT_SECTION ended after {} of {want} values",
                    weights.len()
                )))
            }
            Section::Coords => {
                return Err(syntax(format!(
                    "NODE_COORD_SECTION ended with {want} node(s) missing"
                )))
            }
            Section::Header | Section::Skip => section = Section::Header,
        }

        let (key, value) = match line.find(':') {
            Some(p) => (line[..p].trim(), line[p + 1..].trim()),
            None => (line, ""),
        };
        match key {
            "EOF" => break,
            "NAME" => name = value.to_string(),
            "COMMENT" => {
                if !comment.is_empty() {
                    comment.push('\n');
                }
                comment.push_str(value);
            }
            "TYPE" => {
                kind = Some(match value {
                    "ATSP" => Kind::Atsp,
                    "TSP" => Kind::Tsp,
                    _ => {
                        return Err(TsplibError::Unsupported {
                            what: "TYPE",
                            value: value.to_string(),
                        })
                    }
                })
            }
            "DIMENSION" => {
                let d: usize = value
                    .parse()
                    .map_err(|_| syntax(format!("bad DIMENSION {value:?}")))?;
                if d == 0 || d > MAX_DIMENSION {
                    return Err(syntax(format!("DIMENSION {d} outside 1..={MAX_DIMENSION}")));
                }
                dim = Some(d);
            }
            "EDGE_WEIGHT_TYPE" => {
                wtype = Some(match value {
                    "EXPLICIT" => WeightType::Explicit,
                    "EUC_2D" => WeightType::Euc2d,
                    "CEIL_2D" => WeightType::Ceil2d,
                    "ATT" => WeightType::Att,
                    "GEO" => WeightType::Geo,
                    _ => {
                        return Err(TsplibError::Unsupported {
                            what: "EDGE_WEIGHT_TYPE",
                            value: value.to_string(),
                        })
                    }
                })
            }
            "EDGE_WEIGHT_FORMAT" => {
                format = Some(
                    Format::parse(value).ok_or_else(|| TsplibError::Unsupported {
                        what: "EDGE_WEIGHT_FORMAT",
                        value: value.to_string(),
                    })?,
                )
            }
            "EDGE_WEIGHT_SECTION" => {
                let d = dim.ok_or_else(|| syntax("EDGE_WEIGHT_SECTION before DIMENSION".into()))?;
                let f = format.ok_or_else(|| {
                    syntax("EDGE_WEIGHT_SECTION before EDGE_WEIGHT_FORMAT".into())
                })?;
                if seen_weights {
                    return Err(syntax("second EDGE_WEIGHT_SECTION".into()));
                }
                seen_weights = true;
                want = f.count(d);
                weights.reserve(want);
                section = if want == 0 {
                    Section::Header
                } else {
                    Section::Weights
                };
                trailing_values(value, line_no)?;
            }
            "NODE_COORD_SECTION" => {
                let d = dim.ok_or_else(|| syntax("NODE_COORD_SECTION before DIMENSION".into()))?;
                if seen_coords {
                    return Err(syntax("second NODE_COORD_SECTION".into()));
                }
                seen_coords = true;
                coords = vec![None; d];
                want = d;
                section = Section::Coords;
                trailing_values(value, line_no)?;
            }
            "NODE_COORD_TYPE" | "DISPLAY_DATA_TYPE" | "CAPACITY" => {}
            k if k.ends_with("_SECTION") => section = Section::Skip,
            _ => return Err(syntax(format!("unknown keyword {key:?}"))),
        }
    }
    match section {
        Section::Weights => {
            return Err(TsplibError::Syntax {
                line: text.lines().count(),
                message: format!(
                    "file ended after {} of {want} EDGE_WEIGHT_SECTION values",
                    weights.len()
                ),
            })
        }
        Section::Coords => {
            return Err(TsplibError::Syntax {
                line: text.lines().count(),
                message: format!("file ended with {want} node coordinate(s) missing"),
            })
        }
        Section::Header | Section::Skip => {}
    }

    let kind = kind.ok_or(TsplibError::Missing("TYPE"))?;
    let n = dim.ok_or(TsplibError::Missing("DIMENSION"))?;
    let wtype = wtype.ok_or(TsplibError::Missing("EDGE_WEIGHT_TYPE"))?;
    let mut costs = vec![0i64; n * n];
    if wtype == WeightType::Explicit {
        let f = format.ok_or(TsplibError::Missing("EDGE_WEIGHT_FORMAT"))?;
        if !seen_weights {
            return Err(TsplibError::Missing("EDGE_WEIGHT_SECTION"));
        }
        if kind == Kind::Atsp && f != Format::Full {
            return Err(TsplibError::Unsupported {
                what: "ATSP edge weight format (only FULL_MATRIX is asymmetric)",
                value: format!("{f:?}"),
            });
        }
        for (&(i, j), &w) in f.cells(n).iter().zip(&weights) {
            costs[i * n + j] = w;
            if f != Format::Full {
                costs[j * n + i] = w;
            }
        }
    } else {
        if !seen_coords {
            return Err(TsplibError::Missing("NODE_COORD_SECTION"));
        }
        let pts: Vec<(f64, f64)> = coords.iter().map(|p| p.unwrap_or((0.0, 0.0))).collect();
        for i in 0..n {
            for j in 0..n {
                if i != j {
                    costs[i * n + j] = distance(wtype, pts[i], pts[j]);
                }
            }
        }
    }
    Ok(Instance {
        name,
        kind,
        comment,
        matrix: Matrix::new(n, costs)?,
    })
}

/// Data on the same line as a section keyword is not part of TSPLIB; reject it loudly.
fn trailing_values(value: &str, line: usize) -> Result<(), TsplibError> {
    if value.is_empty() {
        Ok(())
    } else {
        Err(TsplibError::Syntax {
            line,
            message: format!("unexpected {value:?} after section keyword"),
        })
    }
}

fn parse_weight(tok: &str) -> Result<i64, String> {
    if let Ok(v) = tok.parse::<i64>() {
        return Ok(v);
    }
    match tok.parse::<f64>() {
        Ok(v) if v.is_finite() && v.fract() == 0.0 && v.abs() < 9.0e15 => Ok(v as i64),
        Ok(_) => Err(format!("edge weight {tok:?} is not an integer")),
        Err(_) => Err(format!("bad edge weight token {tok:?}")),
    }
}

/// TSPLIB's nint: round half up, then truncate.
fn nint(x: f64) -> i64 {
    (x + 0.5) as i64
}

/// The distance functions of TSPLIB 95, section 2.
fn distance(t: WeightType, a: (f64, f64), b: (f64, f64)) -> i64 {
    let (dx, dy) = (a.0 - b.0, a.1 - b.1);
    match t {
        WeightType::Euc2d => nint((dx * dx + dy * dy).sqrt()),
        WeightType::Ceil2d => (dx * dx + dy * dy).sqrt().ceil() as i64,
        WeightType::Att => {
            let r = ((dx * dx + dy * dy) / 10.0).sqrt();
            let t = nint(r);
            if (t as f64) < r {
                t + 1
            } else {
                t
            }
        }
        WeightType::Geo => geo(a, b),
        WeightType::Explicit => 0,
    }
}

/// GEO distance in km. TSPLIB writes `deg = nint(x)` but its published optima (and the
/// reference code) truncate: coordinates are DDD.MM with minutes in the fraction, so the
/// degree part is the integer part.
fn geo(a: (f64, f64), b: (f64, f64)) -> i64 {
    // TSPLIB's truncated π, not the exact constant: the published optima depend on it.
    #[allow(clippy::approx_constant)]
    const PI: f64 = 3.141592;
    const RRR: f64 = 6378.388;
    let rad = |x: f64| {
        let deg = x.trunc();
        let min = x - deg;
        PI * (deg + 5.0 * min / 3.0) / 180.0
    };
    let (lat_a, lon_a) = (rad(a.0), rad(a.1));
    let (lat_b, lon_b) = (rad(b.0), rad(b.1));
    let q1 = (lon_a - lon_b).cos();
    let q2 = (lat_a - lat_b).cos();
    let q3 = (lat_a + lat_b).cos();
    let arg = (0.5 * ((1.0 + q1) * q2 - (1.0 - q1) * q3)).clamp(-1.0, 1.0);
    (RRR * arg.acos() + 1.0) as i64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn syntax_line(r: Result<Instance, TsplibError>) -> usize {
        match r {
            Err(TsplibError::Syntax { line, .. }) => line,
            other => panic!("expected a syntax error, got {other:?}"),
        }
    }

    #[test]
    fn full_matrix_wrapped_and_irregular() {
        let t = "NAME:  tiny \nTYPE : ATSP\nDIMENSION:3\nEDGE_WEIGHT_TYPE: EXPLICIT\n\
                 EDGE_WEIGHT_FORMAT: FULL_MATRIX \nEDGE_WEIGHT_SECTION\n 9999  1\n 2 3 9999\n\t4 5 6 9999";
        let inst = parse(t).unwrap();
        assert_eq!(inst.name, "tiny");
        assert_eq!(inst.kind, Kind::Atsp);
        let m = &inst.matrix;
        assert_eq!(
            (m.cost(0, 1), m.cost(0, 2), m.cost(1, 0), m.cost(1, 2)),
            (1, 2, 3, 4)
        );
        assert_eq!((m.cost(2, 0), m.cost(2, 1), m.cost(1, 1)), (5, 6, 0));
    }

    #[test]
    fn triangular_formats_agree() {
        // Symmetric 4-node matrix d(i,j) = 10*min + max (i≠j), in each layout.
        let d = |i: usize, j: usize| (10 * i.min(j) + i.max(j)) as i64;
        let layouts: [(&str, Vec<(usize, usize)>); 5] = [
            ("UPPER_ROW", Format::UpperRow.cells(4)),
            ("LOWER_ROW", Format::LowerRow.cells(4)),
            ("UPPER_DIAG_ROW", Format::UpperDiagRow.cells(4)),
            ("LOWER_DIAG_ROW", Format::LowerDiagRow.cells(4)),
            ("FULL_MATRIX", Format::Full.cells(4)),
        ];
        for (name, cells) in layouts {
            let nums: Vec<String> = cells
                .iter()
                .map(|&(i, j)| {
                    if i == j {
                        "0".into()
                    } else {
                        d(i, j).to_string()
                    }
                })
                .collect();
            let t = format!(
                "NAME: t\nTYPE: TSP\nDIMENSION: 4\nEDGE_WEIGHT_TYPE: EXPLICIT\n\
                 EDGE_WEIGHT_FORMAT: {name}\nEDGE_WEIGHT_SECTION\n{}\nEOF\n",
                nums.join("\n")
            );
            let m = parse(&t).unwrap().matrix;
            for i in 0..4 {
                for j in 0..4 {
                    let want = if i == j { 0 } else { d(i, j) };
                    assert_eq!(m.cost(i, j), want, "{name} ({i},{j})");
                }
            }
        }
    }

    #[test]
    fn coordinate_distances() {
        let t = "NAME : c\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EUC_2D\n\
                 NODE_COORD_SECTION\n3 0 4.6\n1 0 0\n2 3.0e0 0\nEOF\n";
        let m = parse(t).unwrap().matrix;
        assert_eq!(m.cost(0, 1), 3);
        assert_eq!(m.cost(0, 2), 5); // 4.6 rounds to 5
        assert_eq!(m.cost(1, 2), 5); // sqrt(9 + 21.16) = 5.49
        let t = t.replace("EUC_2D", "ATT");
        let m = parse(&t).unwrap().matrix;
        // sqrt(9/10) = 0.949 → nint 1 ≥ r, so 1.
        assert_eq!(m.cost(0, 1), 1);
    }

    #[test]
    fn geo_truncates_degrees() {
        // 95.59 is 95°59': with nint the degree part would be 96 and the distance off.
        let a = (16.47, 96.10);
        let b = (21.52, 95.59);
        let d = geo(a, b);
        // Great-circle distance between 16°47'N 96°10'E and 21°52'N 95°59'E is about 566 km
        // (+1 from TSPLIB's rounding); reading 95.59 as 96° − 0.41' would give about 573.
        assert!((563..=569).contains(&d), "{d}");
        assert_eq!(geo(a, a), 1);
        assert_eq!(geo(a, b), geo(b, a));
    }

    #[test]
    fn malformed_inputs_give_errors() {
        let head = "NAME: x\nTYPE: ATSP\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EXPLICIT\n\
                    EDGE_WEIGHT_FORMAT: FULL_MATRIX\nEDGE_WEIGHT_SECTION\n";
        assert_eq!(syntax_line(parse(&format!("{head}0 1 2\nEOF\n"))), 8);
        assert_eq!(syntax_line(parse(&format!("{head}0 1 2 x\n"))), 7);
        assert_eq!(syntax_line(parse(&format!("{head}0 1 2 3 4\n"))), 7);
        assert_eq!(syntax_line(parse(&format!("{head}0 1.5 2 3\n"))), 7);
        assert_eq!(syntax_line(parse(&format!("{head}0 1 2\n"))), 7);
        assert!(matches!(
            parse("NAME: x\nTYPE: ATSP\n"),
            Err(TsplibError::Missing("DIMENSION"))
        ));
        assert!(matches!(
            parse("TYPE: HCP\n"),
            Err(TsplibError::Unsupported { what: "TYPE", .. })
        ));
        assert_eq!(syntax_line(parse("DIMENSION: -3\n")), 1);
        assert_eq!(syntax_line(parse("TYPE: TSP\nFOO: 1\n")), 2);
        assert!(parse("").is_err());
        let coords = "TYPE: TSP\nDIMENSION: 2\nEDGE_WEIGHT_TYPE: EUC_2D\nNODE_COORD_SECTION\n";
        assert_eq!(syntax_line(parse(&format!("{coords}1 0 0\n1 1 1\n"))), 6);
        assert_eq!(syntax_line(parse(&format!("{coords}1 0 0\n3 1 1\n"))), 6);
        assert_eq!(syntax_line(parse(&format!("{coords}1 0 0\nEOF\n"))), 6);
        assert_eq!(syntax_line(parse(&format!("{coords}1 0 nan\n"))), 5);
        assert!(matches!(
            parse(&format!("{coords}1 0 0\n2 1 1e300\n")),
            Err(TsplibError::Matrix(_))
        ));
    }

    #[test]
    fn read_reports_missing_file() {
        let e = read(Path::new("/nonexistent/x.atsp")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/x.atsp"));
    }
}
