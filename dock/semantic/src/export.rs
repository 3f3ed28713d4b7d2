//! Department sections for spreadsheets and other programs: one row per section.

use crate::result::SemanticMap;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SectionRow {
    pub store: String,
    pub run: String,
    pub shelf: usize,
    pub side: usize,
    pub department: String,
    pub start_m: f64,
    pub end_m: f64,
    pub length_m: f64,
}

pub fn section_rows(map: &SemanticMap) -> Vec<SectionRow> {
    map.sections
        .iter()
        .map(|s| SectionRow {
            store: map.store.clone(),
            run: map.run.clone(),
            shelf: s.shelf,
            side: s.side,
            department: s.department.clone(),
            start_m: s.start_m,
            end_m: s.end_m,
            length_m: s.length_m(),
        })
        .collect()
}

pub fn sections_json(map: &SemanticMap) -> Result<String, serde_json::Error> {
    serde_json::to_string_pretty(&section_rows(map))
}

/// RFC 4180 CSV with a header row; lengths in metres to the millimetre.
pub fn sections_csv(map: &SemanticMap) -> String {
    let mut out = String::from("store,run,shelf,side,department,start_m,end_m,length_m\r\n");
    for r in section_rows(map) {
        out.push_str(&format!(
            "{},{},{},{},{},{:.3},{:.3},{:.3}\r\n",
            csv_field(&r.store),
            csv_field(&r.run),
            r.shelf,
            r.side,
            csv_field(&r.department),
            r.start_m,
            r.end_m,
            r.length_m
        ));
    }
    out
}

/// Quoted when it holds a separator, a quote or a line break; quotes doubled.
pub(crate) fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::result::{DepartmentSection, RESULT_FORMAT_VERSION};

    fn map() -> SemanticMap {
        SemanticMap {
            version: RESULT_FORMAT_VERSION,
            store: "model, store".into(),
            run: "run \"7\"".into(),
            departments: vec![],
            sides: vec![],
            sections: vec![
                DepartmentSection {
                    shelf: 1,
                    side: 2,
                    department: "soda".into(),
                    start_m: 0.0,
                    end_m: 1.25,
                },
                DepartmentSection {
                    shelf: 1,
                    side: 2,
                    department: "flu".into(),
                    start_m: 1.25,
                    end_m: 2.0,
                },
            ],
            objects: vec![],
        }
    }

    #[test]
    fn one_row_per_section_in_csv_and_json() {
        let csv = sections_csv(&map());
        let lines: Vec<&str> = csv.split("\r\n").filter(|l| !l.is_empty()).collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(
            lines[1],
            "\"model, store\",\"run \"\"7\"\"\",1,2,soda,0.000,1.250,1.250"
        );
        assert!(lines[2].ends_with("flu,1.250,2.000,0.750"));
        let rows: Vec<SectionRow> = serde_json::from_str(&sections_json(&map()).unwrap()).unwrap();
        assert_eq!(rows.len(), 2);
        assert!((rows[1].length_m - 0.75).abs() < 1e-12);
        assert_eq!(rows[0].store, "model, store");
    }
}
