//! The drugstore departments a synthetic catalog draws from: their names, what their products
//! are called, how big they are and how they are packed.

/// The front face's shape, which decides shading and a cap.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Package {
    Box,
    Bottle,
    Can,
    Tube,
    Bag,
    Jar,
}

/// One department's recipe. Sizes are front-face metres (width, height) and depth ranges.
#[derive(Debug, Clone, Copy)]
pub struct DepartmentKind {
    pub id: &'static str,
    pub name: &'static str,
    pub kinds: &'static [&'static str],
    pub packages: &'static [Package],
    pub width_m: (f64, f64),
    pub height_m: (f64, f64),
    pub depth_m: (f64, f64),
    /// Departments (ids) that also stock some of this department's products, as Seasonal Flu
    /// carries cold medicine and lip balm (paper III-A).
    pub shared_into: &'static [&'static str],
}

/// In the order a catalog with `D` departments takes them: the first six are the paper's model
/// store's mix (Medicine, Seasonal Flu and Skin Care among them).
pub const DEPARTMENTS: &[DepartmentKind] = &[
    DepartmentKind {
        id: "medicine",
        name: "Medicine",
        kinds: &[
            "PAIN RELIEF",
            "ALLERGY",
            "ANTACID",
            "IBUPROFEN",
            "SLEEP AID",
            "ASPIRIN",
            "COLD TABS",
        ],
        packages: &[Package::Box, Package::Box, Package::Bottle],
        width_m: (0.05, 0.12),
        height_m: (0.08, 0.16),
        depth_m: (0.03, 0.06),
        shared_into: &["flu"],
    },
    DepartmentKind {
        id: "flu",
        name: "Seasonal Flu",
        kinds: &[
            "COLD & FLU",
            "COUGH SYRUP",
            "NASAL SPRAY",
            "LOZENGES",
            "VAPOR RUB",
            "NIGHT TIME",
        ],
        packages: &[Package::Box, Package::Bottle, Package::Jar],
        width_m: (0.05, 0.12),
        height_m: (0.08, 0.20),
        depth_m: (0.03, 0.07),
        shared_into: &[],
    },
    DepartmentKind {
        id: "skin_care",
        name: "Skin Care",
        kinds: &[
            "LOTION",
            "SUNSCREEN",
            "FACE WASH",
            "MOISTURIZER",
            "HAND CREAM",
            "LIP BALM",
        ],
        packages: &[Package::Bottle, Package::Tube, Package::Jar],
        width_m: (0.05, 0.10),
        height_m: (0.10, 0.22),
        depth_m: (0.03, 0.06),
        shared_into: &["flu"],
    },
    DepartmentKind {
        id: "cereal",
        name: "Cereal",
        kinds: &[
            "CORN FLAKES",
            "OAT RINGS",
            "BRAN",
            "GRANOLA",
            "HONEY PUFFS",
            "MUESLI",
        ],
        packages: &[Package::Box],
        width_m: (0.19, 0.30),
        height_m: (0.25, 0.35),
        depth_m: (0.06, 0.09),
        shared_into: &[],
    },
    DepartmentKind {
        id: "soda",
        name: "Soda",
        kinds: &[
            "COLA",
            "LEMON LIME",
            "ROOT BEER",
            "GINGER ALE",
            "ORANGE",
            "TONIC",
        ],
        packages: &[Package::Can, Package::Bottle, Package::Box],
        width_m: (0.066, 0.27),
        height_m: (0.12, 0.33),
        depth_m: (0.066, 0.20),
        shared_into: &[],
    },
    DepartmentKind {
        id: "snacks",
        name: "Snacks",
        kinds: &[
            "POTATO CHIPS",
            "PRETZELS",
            "POPCORN",
            "TORTILLAS",
            "CRACKERS",
            "NUT MIX",
        ],
        packages: &[Package::Bag, Package::Bag, Package::Box],
        width_m: (0.15, 0.30),
        height_m: (0.18, 0.35),
        depth_m: (0.05, 0.10),
        shared_into: &[],
    },
    DepartmentKind {
        id: "baby",
        name: "Baby",
        kinds: &["DIAPERS", "WIPES", "BABY LOTION", "FORMULA", "BABY WASH"],
        packages: &[Package::Box, Package::Bag, Package::Bottle],
        width_m: (0.08, 0.35),
        height_m: (0.12, 0.35),
        depth_m: (0.05, 0.20),
        shared_into: &["skin_care"],
    },
    DepartmentKind {
        id: "hair_care",
        name: "Hair Care",
        kinds: &[
            "SHAMPOO",
            "CONDITIONER",
            "HAIR GEL",
            "HAIR SPRAY",
            "DRY SHAMPOO",
        ],
        packages: &[Package::Bottle, Package::Bottle, Package::Tube],
        width_m: (0.06, 0.12),
        height_m: (0.15, 0.30),
        depth_m: (0.04, 0.08),
        shared_into: &[],
    },
    DepartmentKind {
        id: "oral_care",
        name: "Oral Care",
        kinds: &[
            "TOOTHPASTE",
            "MOUTHWASH",
            "FLOSS",
            "WHITENING",
            "TOOTHBRUSH",
        ],
        packages: &[Package::Box, Package::Bottle, Package::Tube],
        width_m: (0.05, 0.20),
        height_m: (0.08, 0.25),
        depth_m: (0.03, 0.08),
        shared_into: &[],
    },
    DepartmentKind {
        id: "pet",
        name: "Pet",
        kinds: &[
            "DOG FOOD",
            "CAT FOOD",
            "CAT LITTER",
            "PET TREATS",
            "CHEW TOYS",
        ],
        packages: &[Package::Bag, Package::Can, Package::Box],
        width_m: (0.08, 0.35),
        height_m: (0.10, 0.35),
        depth_m: (0.06, 0.20),
        shared_into: &[],
    },
    DepartmentKind {
        id: "vitamins",
        name: "Vitamins",
        kinds: &[
            "MULTIVITAMIN",
            "VITAMIN C",
            "VITAMIN D3",
            "FISH OIL",
            "ZINC",
            "IRON",
        ],
        packages: &[Package::Bottle, Package::Jar],
        width_m: (0.05, 0.09),
        height_m: (0.09, 0.18),
        depth_m: (0.05, 0.09),
        shared_into: &["flu"],
    },
    DepartmentKind {
        id: "cosmetics",
        name: "Cosmetics",
        kinds: &[
            "LIPSTICK",
            "MASCARA",
            "NAIL POLISH",
            "FOUNDATION",
            "EYE LINER",
        ],
        packages: &[Package::Box, Package::Tube],
        width_m: (0.05, 0.10),
        height_m: (0.08, 0.18),
        depth_m: (0.02, 0.05),
        shared_into: &[],
    },
];

/// Variant words: a family's members differ by these (and an accent colour).
pub const VARIANTS: &[&str] = &[
    "ORIGINAL",
    "EXTRA",
    "MAX",
    "KIDS",
    "LITE",
    "MINT",
    "BERRY",
    "CHERRY",
    "HONEY",
    "CITRUS",
    "SENSITIVE",
    "ULTRA",
    "FAMILY",
    "MINI",
    "PLUS",
    "NIGHT",
    "DAY",
    "FRESH",
    "CLASSIC",
    "ZERO",
];

/// Syllables for brand names.
pub const SYLLABLES: &[&str] = &[
    "VA", "LO", "RI", "NU", "TRA", "MED", "ZEN", "KO", "BEL", "SOL", "PRI", "MA", "DEX", "FLO",
    "CA", "VI", "TER", "NO", "QUI", "RA", "SAN", "OR", "LU", "PEX", "GO", "BIO", "AM", "EL",
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recipes_stay_in_the_brief_s_size_bounds_and_share_only_into_known_departments() {
        for d in DEPARTMENTS {
            assert!(
                d.width_m.0 >= 0.05 && d.width_m.1 <= 0.35 && d.width_m.0 < d.width_m.1,
                "{}",
                d.id
            );
            assert!(
                d.height_m.0 >= 0.08 && d.height_m.1 <= 0.35 && d.height_m.0 < d.height_m.1,
                "{}",
                d.id
            );
            assert!(!d.kinds.is_empty() && !d.packages.is_empty());
            for s in d.shared_into {
                assert!(
                    DEPARTMENTS.iter().any(|o| o.id == *s && o.id != d.id),
                    "{}",
                    d.id
                );
            }
        }
    }
}
