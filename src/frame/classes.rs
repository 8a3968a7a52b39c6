//! The class table every stage and sink shares.

use std::collections::HashMap;

/// Class id 0 is reserved: unlabelled, invalid or ignored points.
pub const UNLABELLED: u16 = 0;

/// One semantic class.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClassInfo {
    /// Dense id, 0 = unlabelled.
    pub id: u16,
    /// Name, kebab-case (`traffic-sign`).
    pub name: String,
    /// Display colour, RGB.
    pub color: [u8; 3],
    /// Countable objects ("things") get instances and boxes; "stuff" does not.
    pub thing: bool,
}

/// The ordered list of classes; `classes[id].id == id`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClassTable {
    classes: Vec<ClassInfo>,
    by_name: HashMap<String, u16>,
}

impl ClassTable {
    /// Build a table from `(name, colour, thing)` rows; ids follow the order,
    /// and id 0 `unlabelled` is prepended.
    pub fn new<'a>(rows: impl IntoIterator<Item = (&'a str, [u8; 3], bool)>) -> Self {
        let mut classes = vec![ClassInfo {
            id: UNLABELLED,
            name: "unlabelled".into(),
            color: [0, 0, 0],
            thing: false,
        }];
        for (name, color, thing) in rows {
            classes.push(ClassInfo {
                id: classes.len() as u16,
                name: name.into(),
                color,
                thing,
            });
        }
        let by_name = classes.iter().map(|c| (c.name.clone(), c.id)).collect();
        Self { classes, by_name }
    }

    /// SemanticKITTI's 19 evaluated classes with its display colours.
    pub fn semantic_kitti() -> Self {
        Self::new([
            ("car", [100, 150, 245], true),
            ("bicycle", [100, 230, 245], true),
            ("motorcycle", [30, 60, 150], true),
            ("truck", [80, 30, 180], true),
            ("other-vehicle", [0, 0, 255], true),
            ("person", [255, 30, 30], true),
            ("bicyclist", [255, 40, 200], true),
            ("motorcyclist", [150, 30, 90], true),
            ("road", [255, 0, 255], false),
            ("parking", [255, 150, 255], false),
            ("sidewalk", [75, 0, 75], false),
            ("other-ground", [175, 0, 75], false),
            ("building", [255, 200, 0], false),
            ("fence", [255, 120, 50], false),
            ("vegetation", [0, 175, 0], false),
            ("trunk", [135, 60, 0], false),
            ("terrain", [150, 240, 80], false),
            ("pole", [255, 240, 150], false),
            ("traffic-sign", [255, 0, 0], false),
        ])
    }

    /// Number of classes, unlabelled included.
    pub fn len(&self) -> usize {
        self.classes.len()
    }

    /// Always false: the table holds at least `unlabelled`.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// All classes in id order.
    pub fn iter(&self) -> impl Iterator<Item = &ClassInfo> {
        self.classes.iter()
    }

    /// The class with this id.
    pub fn get(&self, id: u16) -> Option<&ClassInfo> {
        self.classes.get(id as usize)
    }

    /// The id of the class with this name.
    pub fn id(&self, name: &str) -> Option<u16> {
        self.by_name.get(name).copied()
    }

    /// Whether `id` is a thing class (gets instances and boxes).
    pub fn is_thing(&self, id: u16) -> bool {
        self.get(id).is_some_and(|c| c.thing)
    }

    /// The ids of the thing classes.
    pub fn things(&self) -> Vec<u16> {
        (0..self.len() as u16).filter(|&c| self.is_thing(c)).collect()
    }
}

impl Default for ClassTable {
    fn default() -> Self {
        Self::semantic_kitti()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_table_is_semantic_kitti_with_unlabelled_first() {
        let t = ClassTable::default();
        assert_eq!(t.len(), 20);
        assert_eq!(t.get(0).unwrap().name, "unlabelled");
        assert_eq!(t.id("car"), Some(1));
        assert_eq!(t.id("traffic-sign"), Some(19));
        assert!(t.is_thing(t.id("person").unwrap()));
        assert!(!t.is_thing(t.id("road").unwrap()));
        assert!(t.iter().enumerate().all(|(i, c)| c.id as usize == i));
    }
}
