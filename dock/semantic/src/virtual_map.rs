//! The virtual map M_vp (paper IV-D, eq. 5): every sighting of a product either merges into the
//! virtual object already standing there or becomes a new one with the physical size of its most
//! likely class.

use crate::project::{normalise_labels, ProjectedDetection};
use crate::result::{Evidence, SoftLabel};
use crate::side::ShelfSide;
use shared::catalog::Catalog;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VirtualMapConfig {
    /// A sighting whose centre is within this distance (along the face and in height) of an
    /// object on the same side is that object seen again. Below half a narrow product's width
    /// (about 7 cm) so neighbours stay apart, above the projection's few-centimetre scatter.
    pub merge_distance_m: f64,
    /// A sighting whose most likely class is an object's most likely class merges into it
    /// when their centres are within this fraction of that product's width along the face
    /// and of its height up it: two facings of one product cannot overlap by more than half,
    /// while a look-alike's votes (a cereal box taken for crackers) scatter by a third of its
    /// width from frame to frame, and unmerged each sighting would count as another product.
    pub same_class_fraction: f64,
}

impl Default for VirtualMapConfig {
    fn default() -> Self {
        Self {
            merge_distance_m: 0.03,
            same_class_fraction: 0.5,
        }
    }
}

/// One product on the shelf as the robot believes it: a soft label (eq. 5) and a full-sized
/// model of its most likely class.
#[derive(Debug, Clone, PartialEq)]
pub struct VirtualObject {
    pub along_m: f64,
    pub height_m: f64,
    /// Physical size of the most likely class (catalog).
    pub width_m: f64,
    pub object_height_m: f64,
    /// Most likely first, summing to one.
    pub labels: Vec<SoftLabel>,
    /// Sum of the merged sightings' scores.
    pub weight: f64,
    pub sightings: usize,
    /// The strongest sightings, best first.
    pub evidence: Vec<Evidence>,
}

/// Sightings kept per object: enough photographs to judge a label by, bounded so a product
/// seen in every frame of a slow pass does not grow the result.
pub const MAX_EVIDENCE: usize = 4;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VirtualMapError {
    #[error("detection names side {side}, but the map has {sides} sides")]
    NoSuchSide { side: usize, sides: usize },
    #[error("product {0:?} is not in the catalog")]
    UnknownProduct(String),
    #[error("detection has no usable class probabilities")]
    NoLabels,
}

#[derive(Debug, Clone, PartialEq)]
pub struct VirtualMap {
    sides: Vec<ShelfSide>,
    /// Per side, ordered along it.
    objects: Vec<Vec<VirtualObject>>,
    cfg: VirtualMapConfig,
}

impl VirtualMap {
    pub fn new(sides: Vec<ShelfSide>, cfg: VirtualMapConfig) -> Self {
        let objects = vec![Vec::new(); sides.len()];
        Self {
            sides,
            objects,
            cfg,
        }
    }

    pub fn sides(&self) -> &[ShelfSide] {
        &self.sides
    }

    /// The objects on side `i`, ordered along it (empty for an unknown side).
    pub fn objects_on(&self, i: usize) -> &[VirtualObject] {
        self.objects.get(i).map_or(&[], Vec::as_slice)
    }

    pub fn len(&self) -> usize {
        self.objects.iter().map(Vec::len).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Adds one sighting; returns the index (along its side) of the object it merged into or
    /// created.
    pub fn add(
        &mut self,
        det: &ProjectedDetection,
        catalog: &Catalog,
    ) -> Result<usize, VirtualMapError> {
        let sides = self.sides.len();
        let list = self
            .objects
            .get_mut(det.side)
            .ok_or(VirtualMapError::NoSuchSide {
                side: det.side,
                sides,
            })?;
        let labels = normalise_labels(&det.labels).ok_or(VirtualMapError::NoLabels)?;
        if let Some(l) = labels.iter().find(|l| catalog.product(&l.upc).is_none()) {
            return Err(VirtualMapError::UnknownProduct(l.upc.clone()));
        }
        // A zero score still counts as a sighting, just barely.
        let w = det.score.max(1e-9);
        let r = self.cfg.merge_distance_m;
        let top = &labels[0].upc;
        let (same_along, same_height) = catalog.product(top).map_or((0.0, 0.0), |p| {
            (
                self.cfg.same_class_fraction * p.width_m,
                self.cfg.same_class_fraction * p.height_m,
            )
        });
        let reach = r.max(same_along);
        let lo = list.partition_point(|o| o.along_m < det.along_m - reach);
        let near = list[lo..]
            .iter()
            .enumerate()
            .take_while(|(_, o)| o.along_m <= det.along_m + reach)
            .filter(|(_, o)| {
                let (da, dh) = (
                    (o.along_m - det.along_m).abs(),
                    (o.height_m - det.height_m).abs(),
                );
                libm::hypot(da, dh) <= r
                    || (o.labels.first().is_some_and(|l| &l.upc == top)
                        && da <= same_along
                        && dh <= same_height)
            })
            .map(|(k, o)| {
                (
                    lo + k,
                    libm::hypot(o.along_m - det.along_m, o.height_m - det.height_m),
                )
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(k, _)| k);
        let index = match near {
            Some(k) => {
                let o = &mut list[k];
                let total = o.weight + w;
                o.along_m = (o.along_m * o.weight + det.along_m * w) / total;
                o.height_m = (o.height_m * o.weight + det.height_m * w) / total;
                o.labels = accumulate(&o.labels, o.weight, &labels, w);
                o.weight = total;
                o.sightings += 1;
                keep_evidence(&mut o.evidence, det.evidence.as_ref());
                resize(o, catalog)?;
                // Averaging moved it a little: keep the side ordered.
                let mut k = k;
                while k > 0 && list[k - 1].along_m > list[k].along_m {
                    list.swap(k - 1, k);
                    k -= 1;
                }
                while k + 1 < list.len() && list[k + 1].along_m < list[k].along_m {
                    list.swap(k, k + 1);
                    k += 1;
                }
                k
            }
            None => {
                let mut o = VirtualObject {
                    along_m: det.along_m,
                    height_m: det.height_m,
                    width_m: 0.0,
                    object_height_m: 0.0,
                    labels,
                    weight: w,
                    sightings: 1,
                    evidence: Vec::new(),
                };
                keep_evidence(&mut o.evidence, det.evidence.as_ref());
                resize(&mut o, catalog)?;
                let k = list.partition_point(|x| x.along_m <= o.along_m);
                list.insert(k, o);
                k
            }
        };
        Ok(index)
    }
}

/// Inserts a sighting by score, dropping the weakest beyond [`MAX_EVIDENCE`].
fn keep_evidence(list: &mut Vec<Evidence>, e: Option<&Evidence>) {
    let Some(e) = e else { return };
    let k = list.partition_point(|x| x.score >= e.score);
    if k < MAX_EVIDENCE {
        list.insert(k, e.clone());
        list.truncate(MAX_EVIDENCE);
    }
}

/// Class masses weighted by the sightings' weights, renormalised (eq. 6).
fn accumulate(a: &[SoftLabel], wa: f64, b: &[SoftLabel], wb: f64) -> Vec<SoftLabel> {
    let mut out: Vec<SoftLabel> = a
        .iter()
        .map(|l| SoftLabel {
            upc: l.upc.clone(),
            prob: l.prob * wa,
        })
        .collect();
    for l in b {
        match out.iter_mut().find(|x| x.upc == l.upc) {
            Some(x) => x.prob += l.prob * wb,
            None => out.push(SoftLabel {
                upc: l.upc.clone(),
                prob: l.prob * wb,
            }),
        }
    }
    normalise_labels(&out).unwrap_or(out)
}

fn resize(o: &mut VirtualObject, catalog: &Catalog) -> Result<(), VirtualMapError> {
    let top = o.labels.first().ok_or(VirtualMapError::NoLabels)?;
    let p = catalog
        .product(&top.upc)
        .ok_or_else(|| VirtualMapError::UnknownProduct(top.upc.clone()))?;
    o.width_m = p.width_m;
    o.object_height_m = p.height_m;
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use shared::catalog::{Department, Product, Template, CATALOG_FORMAT_VERSION};
    use shared::geometry::Point2;

    /// Products `name` with departments and widths, for tests across the crate.
    pub(crate) fn catalog(products: &[(&str, &[&str], f64)]) -> Catalog {
        let mut departments: Vec<String> = products
            .iter()
            .flat_map(|p| p.1.iter().map(|d| d.to_string()))
            .collect();
        departments.sort();
        departments.dedup();
        Catalog {
            version: CATALOG_FORMAT_VERSION,
            name: "test".into(),
            departments: departments
                .iter()
                .map(|d| Department {
                    id: d.clone(),
                    name: d.to_uppercase(),
                })
                .collect(),
            products: products
                .iter()
                .map(|(upc, depts, w)| Product {
                    upc: upc.to_string(),
                    name: upc.to_string(),
                    width_m: *w,
                    height_m: 0.2,
                    depth_m: 0.1,
                    departments: depts.iter().map(|d| d.to_string()).collect(),
                    templates: vec![Template {
                        image: format!("{upc}.png"),
                        mask: None,
                    }],
                })
                .collect(),
        }
    }

    fn det(
        side: usize,
        along: f64,
        height: f64,
        labels: &[(&str, f64)],
        score: f64,
    ) -> ProjectedDetection {
        ProjectedDetection {
            point: [0.0; 3],
            side,
            along_m: along,
            height_m: height,
            labels: labels
                .iter()
                .map(|(u, p)| SoftLabel {
                    upc: u.to_string(),
                    prob: *p,
                })
                .collect(),
            score,
            evidence: Some(Evidence {
                frame_id: (score * 1000.0) as i64,
                bbox_px: [0.0, 0.0, 10.0, 10.0],
                upc: labels.first().map_or(String::new(), |l| l.0.to_string()),
                score,
            }),
        }
    }

    #[test]
    fn an_object_keeps_its_strongest_sightings_best_first() {
        let cat = catalog(&[("a", &["x"], 0.10)]);
        let mut m = VirtualMap::new(sides(1), VirtualMapConfig::default());
        for score in [0.5, 2.0, 1.0, 3.0, 0.25, 1.5] {
            m.add(&det(0, 1.0, 0.4, &[("a", 1.0)], score), &cat)
                .unwrap();
        }
        let o = &m.objects_on(0)[0];
        assert_eq!(o.sightings, 6);
        let kept: Vec<i64> = o.evidence.iter().map(|e| e.frame_id).collect();
        assert_eq!(kept, vec![3000, 2000, 1500, 1000]);
    }

    fn sides(n: usize) -> Vec<ShelfSide> {
        (0..n)
            .map(|i| ShelfSide {
                shelf: 0,
                side: i,
                start: Point2::new(0.0, i as f64),
                end: Point2::new(3.0, i as f64),
            })
            .collect()
    }

    #[test]
    fn nearby_sightings_merge_with_weighted_labels_and_positions() {
        let cat = catalog(&[("a", &["x"], 0.10), ("b", &["x"], 0.30)]);
        let mut m = VirtualMap::new(sides(2), VirtualMapConfig::default());
        assert_eq!(
            m.add(&det(0, 1.0, 0.5, &[("a", 0.6), ("b", 0.4)], 1.0), &cat),
            Ok(0)
        );
        assert!((m.objects_on(0)[0].width_m - 0.10).abs() < 1e-12);
        // 2 cm away with three times the weight: merges, and b now leads.
        assert_eq!(m.add(&det(0, 1.02, 0.5, &[("b", 1.0)], 3.0), &cat), Ok(0));
        let o = &m.objects_on(0)[0];
        assert_eq!(o.sightings, 2);
        assert!((o.along_m - 1.015).abs() < 1e-12, "{}", o.along_m);
        assert_eq!(o.labels[0].upc, "b");
        // (0.4·1 + 1·3) / 4 = 0.85; the mass of a: 0.6 / 4 = 0.15.
        assert!((o.labels[0].prob - 0.85).abs() < 1e-12);
        assert!((o.labels[1].prob - 0.15).abs() < 1e-12);
        assert!(
            (o.width_m - 0.30).abs() < 1e-12,
            "resized to the new leading class"
        );
        // Farther than the threshold along, or in height, or on another side: new objects.
        assert_eq!(m.add(&det(0, 0.9, 0.5, &[("a", 1.0)], 1.0), &cat), Ok(0));
        assert_eq!(m.add(&det(0, 1.02, 0.9, &[("a", 1.0)], 1.0), &cat), Ok(2));
        assert_eq!(m.add(&det(1, 1.0, 0.5, &[("a", 1.0)], 1.0), &cat), Ok(0));
        assert_eq!(m.objects_on(0).len(), 3);
        assert_eq!(m.len(), 4);
        let along: Vec<f64> = m.objects_on(0).iter().map(|o| o.along_m).collect();
        assert!(along.windows(2).all(|w| w[0] <= w[1]), "{along:?}");
        // The nearest of two candidates wins.
        assert_eq!(m.add(&det(0, 0.92, 0.5, &[("a", 1.0)], 1.0), &cat), Ok(0));
        assert_eq!(m.objects_on(0)[0].sightings, 2);
    }

    /// A look-alike's sightings scatter by a third of its width from frame to frame: they are
    /// one object, while facings of one product side by side stay apart, and so does another
    /// class that close.
    #[test]
    fn sightings_of_one_class_within_half_its_width_are_one_object() {
        let cat = catalog(&[("a", &["x"], 0.16), ("b", &["x"], 0.16)]);
        let mut m = VirtualMap::new(sides(1), VirtualMapConfig::default());
        m.add(&det(0, 1.00, 0.5, &[("a", 1.0)], 1.0), &cat).unwrap();
        // 6 cm on and 5 cm up: the same facing.
        assert_eq!(m.add(&det(0, 1.06, 0.55, &[("a", 1.0)], 1.0), &cat), Ok(0));
        assert_eq!(m.objects_on(0)[0].sightings, 2);
        // One width on: the next facing.
        assert_eq!(m.add(&det(0, 1.19, 0.5, &[("a", 1.0)], 1.0), &cat), Ok(1));
        // Another class 6 cm off the first: a neighbour, not a re-sighting.
        assert_eq!(m.add(&det(0, 0.97, 0.5, &[("b", 1.0)], 1.0), &cat), Ok(0));
        // Half a height up (0.1 m) is a shelf's other row.
        assert_eq!(
            m.add(&det(0, 1.03, 0.63, &[("a", 1.0)], 1.0), &cat)
                .map(|_| m.len()),
            Ok(4)
        );
        // Without the rule the first pair stays two objects.
        let cfg = VirtualMapConfig {
            same_class_fraction: 0.0,
            ..VirtualMapConfig::default()
        };
        let mut m = VirtualMap::new(sides(1), cfg);
        m.add(&det(0, 1.00, 0.5, &[("a", 1.0)], 1.0), &cat).unwrap();
        m.add(&det(0, 1.06, 0.55, &[("a", 1.0)], 1.0), &cat)
            .unwrap();
        assert_eq!(m.len(), 2);
    }

    #[test]
    fn bad_sightings_are_errors() {
        let cat = catalog(&[("a", &["x"], 0.10)]);
        let mut m = VirtualMap::new(sides(1), VirtualMapConfig::default());
        assert_eq!(
            m.add(&det(3, 1.0, 0.5, &[("a", 1.0)], 1.0), &cat),
            Err(VirtualMapError::NoSuchSide { side: 3, sides: 1 })
        );
        assert_eq!(
            m.add(&det(0, 1.0, 0.5, &[("zzz", 1.0)], 1.0), &cat),
            Err(VirtualMapError::UnknownProduct("zzz".into()))
        );
        assert_eq!(
            m.add(&det(0, 1.0, 0.5, &[("a", 0.0)], 1.0), &cat),
            Err(VirtualMapError::NoLabels)
        );
        assert!(m.is_empty());
    }
}
