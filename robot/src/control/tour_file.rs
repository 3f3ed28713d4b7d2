//! Reading `tour.json` with a clear error for a missing, malformed or newer-format file.

use shared::tour::{Tour, TOUR_FORMAT_VERSION};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum TourFileError {
    #[error("cannot read the tour {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is not a tour file: {source}")]
    Parse {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error(
        "{path} is tour format version {found}; this robot reads version {TOUR_FORMAT_VERSION}"
    )]
    Version { path: PathBuf, found: u32 },
    #[error("{path} has no waypoints")]
    Empty { path: PathBuf },
}

pub fn read_tour(path: &Path) -> Result<Tour, TourFileError> {
    let text = std::fs::read_to_string(path).map_err(|source| TourFileError::Read {
        path: path.to_owned(),
        source,
    })?;
    let tour: Tour = serde_json::from_str(&text).map_err(|source| TourFileError::Parse {
        path: path.to_owned(),
        source,
    })?;
    if tour.version != TOUR_FORMAT_VERSION {
        return Err(TourFileError::Version {
            path: path.to_owned(),
            found: tour.version,
        });
    }
    if tour.waypoints.is_empty() {
        return Err(TourFileError::Empty {
            path: path.to_owned(),
        });
    }
    Ok(tour)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_files_are_named_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("tour.json");
        assert!(matches!(read_tour(&p), Err(TourFileError::Read { .. })));
        std::fs::write(&p, "{ not json").unwrap();
        let e = read_tour(&p).unwrap_err();
        assert!(matches!(e, TourFileError::Parse { .. }));
        assert!(e.to_string().contains("tour.json"));
        let empty = Tour {
            version: TOUR_FORMAT_VERSION + 1,
            map: "m".into(),
            mode: shared::tour::SegmentMode::Line,
            dock: Default::default(),
            offset_m: 0.61,
            spacing_m: 0.3,
            robot_radius_m: 0.3,
            segments: vec![],
            connections: vec![],
            waypoints: vec![],
            shelf_length_m: 0.0,
            connection_length_m: 0.0,
            total_length_m: 0.0,
        };
        std::fs::write(&p, serde_json::to_string(&empty).unwrap()).unwrap();
        assert!(matches!(read_tour(&p), Err(TourFileError::Version { .. })));
        let empty = Tour {
            version: TOUR_FORMAT_VERSION,
            ..empty
        };
        std::fs::write(&p, serde_json::to_string(&empty).unwrap()).unwrap();
        assert!(matches!(read_tour(&p), Err(TourFileError::Empty { .. })));
    }
}
