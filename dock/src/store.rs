//! Store profiles: everything the dock needs to process a store's runs (map, tour, the shelf
//! sides the tour photographs, the catalog and its template library), copied under
//! `DIR/stores/STORE/` and checked once, at `dock store add`, so a run's jobs never meet a
//! half-made profile.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use rusqlite::Connection;
use semantic::ShelfSide;
use shared::catalog::{load_catalog, save_catalog, Catalog};
use shared::map_io::load_ros_map;
use shared::tour::Tour;
use vision::library::{BuildParams, Library};

use crate::db::{self, DbError};

/// Errors of adding or loading a store profile; each names the file and the problem.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("store name {0:?} is not valid (1-64 of A-Z a-z 0-9 _ . -)")]
    BadName(String),
    #[error("store {0:?} already exists")]
    Exists(String),
    #[error("no store {0:?} (add it with `dock store add`)")]
    Unknown(String),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("map: {0}")]
    Map(#[from] shared::map_io::MapError),
    #[error("catalog: {0}")]
    Catalog(#[from] shared::catalog::CatalogError),
    #[error("library: {0}")]
    Library(#[from] vision::library::LibraryError),
    #[error("the tour photographs shelf {shelf} side {side}, which sides.json lacks")]
    MissingSide { shelf: usize, side: usize },
    #[error("the library lacks catalog products {0:?}")]
    LibraryLacks(Vec<String>),
    #[error("the library has products the catalog lacks: {0:?}")]
    LibraryExtra(Vec<String>),
    #[error(transparent)]
    Db(#[from] DbError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Where `dock store add` puts what it is given.
pub struct StoreSource<'a> {
    pub map: &'a Path,
    /// The folder with `tour.json` and `sides.json` (`robot plan --out`, `hil-sim run`'s `plan/`).
    pub plan: &'a Path,
    pub catalog: &'a Path,
    /// A prebuilt library; built from the catalog when absent.
    pub library: Option<&'a Path>,
}

/// A registered store.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StoreInfo {
    pub name: String,
    /// Relative to the data directory.
    pub dir: String,
    pub products: i64,
    pub sides: i64,
    pub created_ms: i64,
}

/// The folder of a store's profile.
pub fn store_dir(data_dir: &Path, name: &str) -> PathBuf {
    data_dir.join("stores").join(name)
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<T, StoreError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    serde_json::from_str(&text).map_err(|e| StoreError::Invalid {
        path: path.to_path_buf(),
        message: format!("not {what}: {e}"),
    })
}

/// Checks that the library holds exactly the catalog's products.
pub fn check_library(catalog: &Catalog, library: &Library) -> Result<(), StoreError> {
    let want: BTreeSet<&str> = catalog.products.iter().map(|p| p.upc.as_str()).collect();
    let have: BTreeSet<&str> = library.products.iter().map(|p| p.upc.as_str()).collect();
    let lacks: Vec<String> = want.difference(&have).map(|s| s.to_string()).collect();
    if !lacks.is_empty() {
        return Err(StoreError::LibraryLacks(lacks));
    }
    let extra: Vec<String> = have.difference(&want).map(|s| s.to_string()).collect();
    if !extra.is_empty() {
        return Err(StoreError::LibraryExtra(extra));
    }
    Ok(())
}

/// The map YAML with its `image:` naming `image` (the copy sits next to it).
fn retarget_image(yaml: &str, image: &str) -> String {
    yaml.lines()
        .map(|l| {
            if l.trim_start().starts_with("image:") {
                format!("image: {image}")
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
        + "\n"
}

fn copy(from: &Path, to: &Path) -> Result<(), StoreError> {
    if let Some(d) = to.parent() {
        std::fs::create_dir_all(d).map_err(io(d))?;
    }
    std::fs::copy(from, to).map_err(io(from)).map(drop)
}

/// Validates and copies a store profile and records it. Everything is written into a temporary
/// folder first and renamed into place, so a failed `store add` leaves nothing behind.
pub fn add_store(
    conn: &Connection,
    data_dir: &Path,
    name: &str,
    src: &StoreSource<'_>,
) -> Result<StoreInfo, StoreError> {
    if !shared::upload::valid_name(name) {
        return Err(StoreError::BadName(name.to_string()));
    }
    let dir = store_dir(data_dir, name);
    let known: i64 = conn
        .query_row("SELECT COUNT(*) FROM stores WHERE name = ?1", [name], |r| {
            r.get(0)
        })
        .map_err(DbError::from)?;
    if known > 0 || dir.exists() {
        return Err(StoreError::Exists(name.to_string()));
    }
    let map = load_ros_map(src.map)?;
    let tour_path = src.plan.join("tour.json");
    let tour: Tour = read_json(&tour_path, "a tour")?;
    let sides_path = src.plan.join("sides.json");
    let sides: Vec<ShelfSide> = read_json(&sides_path, "a list of shelf sides")?;
    if sides.is_empty() {
        return Err(StoreError::Invalid {
            path: sides_path,
            message: "no shelf sides".into(),
        });
    }
    if let Some(s) = sides
        .iter()
        .find(|s| !(s.length_m().is_finite() && s.length_m() > 0.0))
    {
        return Err(StoreError::Invalid {
            path: sides_path.clone(),
            message: format!("shelf {} side {} has no length", s.shelf, s.side),
        });
    }
    for seg in &tour.segments {
        if !sides
            .iter()
            .any(|s| s.shelf == seg.shelf && s.side == seg.side)
        {
            return Err(StoreError::MissingSide {
                shelf: seg.shelf,
                side: seg.side,
            });
        }
    }
    let (catalog, catalog_dir) = load_catalog(src.catalog)?;
    let library = match src.library {
        Some(p) => Library::load(p)?,
        None => Library::from_catalog(&catalog_dir.join("catalog.json"), &BuildParams::default())?,
    };
    check_library(&catalog, &library)?;

    let stores = data_dir.join("stores");
    std::fs::create_dir_all(&stores).map_err(io(&stores))?;
    let tmp = stores.join(format!(
        ".{name}.tmp-{}",
        crate::auth::random_hex(4).map_err(io(&stores))?
    ));
    let result = (|| {
        std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
        let image_name = map
            .image_path
            .file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_else(|| "map.pgm".into());
        copy(&map.image_path, &tmp.join(&image_name))?;
        let yaml = std::fs::read_to_string(src.map).map_err(io(src.map))?;
        let yaml_out = tmp.join("map.yaml");
        std::fs::write(&yaml_out, retarget_image(&yaml, &image_name)).map_err(io(&yaml_out))?;
        load_ros_map(&yaml_out)?;
        copy(&tour_path, &tmp.join("tour.json"))?;
        copy(&sides_path, &tmp.join("sides.json"))?;
        let cat_out = tmp.join("catalog");
        save_catalog(&catalog, &cat_out)?;
        for p in &catalog.products {
            for t in &p.templates {
                for image in std::iter::once(&t.image).chain(t.mask.as_ref()) {
                    copy(&catalog_dir.join(image), &cat_out.join(image))?;
                }
            }
        }
        load_catalog(&cat_out)?;
        library.save(&tmp.join("library.bin"))?;
        std::fs::rename(&tmp, &dir).map_err(io(&dir))
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    let info = StoreInfo {
        name: name.to_string(),
        dir: Path::new("stores")
            .join(name)
            .to_string_lossy()
            .into_owned(),
        products: catalog.products.len() as i64,
        sides: sides.len() as i64,
        created_ms: db::now_ms(),
    };
    conn.execute(
        "INSERT INTO stores (name, dir, products, sides, created_ms) VALUES (?1, ?2, ?3, ?4, ?5)",
        (
            &info.name,
            &info.dir,
            info.products,
            info.sides,
            info.created_ms,
        ),
    )
    .map_err(DbError::from)?;
    Ok(info)
}

/// The registered stores, by name.
pub fn list_stores(conn: &Connection) -> Result<Vec<StoreInfo>, DbError> {
    let mut st =
        conn.prepare("SELECT name, dir, products, sides, created_ms FROM stores ORDER BY name")?;
    let rows = st.query_map([], |r| {
        Ok(StoreInfo {
            name: r.get(0)?,
            dir: r.get(1)?,
            products: r.get(2)?,
            sides: r.get(3)?,
            created_ms: r.get(4)?,
        })
    })?;
    Ok(rows.collect::<Result<_, _>>()?)
}

/// A store's profile as the jobs use it.
pub struct StoreProfile {
    pub name: String,
    pub dir: PathBuf,
    pub catalog: Catalog,
    pub sides: Vec<ShelfSide>,
    pub library: Library,
}

impl StoreProfile {
    pub fn load(data_dir: &Path, name: &str) -> Result<Self, StoreError> {
        if !shared::upload::valid_name(name) {
            return Err(StoreError::BadName(name.to_string()));
        }
        let dir = store_dir(data_dir, name);
        if !dir.is_dir() {
            return Err(StoreError::Unknown(name.to_string()));
        }
        let (catalog, _) = load_catalog(&dir.join("catalog"))?;
        let sides = read_json(&dir.join("sides.json"), "a list of shelf sides")?;
        let library = load_or_rebuild_library(&dir)?;
        check_library(&catalog, &library)?;
        Ok(Self {
            name: name.to_string(),
            dir,
            catalog,
            sides,
            library,
        })
    }

    pub fn map_yaml(&self) -> PathBuf {
        self.dir.join("map.yaml")
    }
}

/// The store's library; one written by an older build (its format version refused) is rebuilt
/// from the store's own catalog copy and replaced atomically, so an upgraded dock goes on
/// processing instead of failing every frame. A library given at `store add` with other build
/// parameters comes back with the defaults.
fn load_or_rebuild_library(dir: &Path) -> Result<Library, StoreError> {
    let path = dir.join("library.bin");
    match Library::load(&path) {
        Err(vision::library::LibraryError::Version(v)) => {
            eprintln!(
                "dock: {} is library format {v}; rebuilding it from the store's catalog",
                path.display()
            );
            let library = Library::from_catalog(
                &dir.join("catalog").join("catalog.json"),
                &BuildParams::default(),
            )?;
            let tmp = dir.join(format!(
                ".library.bin.tmp-{}",
                crate::auth::random_hex(4).map_err(io(dir))?
            ));
            library.save(&tmp)?;
            std::fs::rename(&tmp, &path).map_err(io(&path))?;
            Ok(library)
        }
        other => Ok(other?),
    }
}

/// Profiles loaded once and shared by every worker (a library is large; loading it per frame
/// would cost more than recognising the frame).
#[derive(Default)]
pub struct ProfileCache {
    loaded: Mutex<HashMap<String, Arc<StoreProfile>>>,
}

impl ProfileCache {
    pub fn get(&self, data_dir: &Path, name: &str) -> Result<Arc<StoreProfile>, StoreError> {
        if let Ok(m) = self.loaded.lock() {
            if let Some(p) = m.get(name) {
                return Ok(p.clone());
            }
        }
        // Loaded outside the lock: two workers may both load a new store once; one copy wins.
        let p = Arc::new(StoreProfile::load(data_dir, name)?);
        if let Ok(mut m) = self.loaded.lock() {
            return Ok(m.entry(name.to_string()).or_insert(p).clone());
        }
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_map_copy_names_its_image_next_to_it() {
        let y = "image: /abs/dir/store.pgm\nresolution: 0.05\n  image:x\n";
        let out = retarget_image(y, "store.pgm");
        assert!(out.starts_with("image: store.pgm\nresolution: 0.05\n"));
        assert_eq!(out.matches("image:").count(), 2);
    }
}
