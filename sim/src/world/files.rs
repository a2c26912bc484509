//! A site on disk: `<stem>.yaml` + `<stem>.png` (map_server) and `<stem>.toml` (name,
//! generator settings and [`Marks`]).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::generate::WorldKind;
use super::map_server::{self, ImageFormat, MapServerError};
use super::{Marks, World};

/// A world with its marks.
#[derive(Debug, Clone, PartialEq)]
pub struct Site {
    pub name: String,
    /// How the generator made it, when it did.
    pub generated: Option<Generated>,
    pub world: World,
    pub marks: Marks,
}

/// The generator's settings for a generated site.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Generated {
    pub kind: WorldKind,
    pub seed: u64,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Sidecar {
    name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    generated: Option<Generated>,
    marks: Marks,
}

/// Why a site could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum SiteError {
    #[error(transparent)]
    Map(#[from] MapServerError),
    #[error("{path}: {what}")]
    Sidecar { path: PathBuf, what: String },
}

/// The three files of the site `<dir>/<stem>`: YAML, PNG and TOML sidecar.
#[must_use]
pub fn site_paths(dir: &Path, stem: &str) -> [PathBuf; 3] {
    ["yaml", "png", "toml"].map(|ext| dir.join(format!("{stem}.{ext}")))
}

/// The sidecar's text for a site.
///
/// # Errors
/// When the marks cannot be expressed in TOML (non-finite numbers).
pub fn sidecar_text(site: &Site) -> Result<String, String> {
    let sidecar = Sidecar {
        name: site.name.clone(),
        generated: site.generated,
        marks: site.marks.clone(),
    };
    toml::to_string(&sidecar).map_err(|e| e.to_string())
}

/// Writes the site's three files into `dir`; returns the YAML's path.
///
/// # Errors
/// When a file cannot be written.
pub fn save_site(dir: &Path, stem: &str, site: &Site) -> Result<PathBuf, SiteError> {
    let yaml = map_server::write(dir, stem, &site.world, ImageFormat::Png)?;
    let [_, _, toml_path] = site_paths(dir, stem);
    let text = sidecar_text(site).map_err(|what| SiteError::Sidecar {
        path: toml_path.clone(),
        what,
    })?;
    std::fs::write(&toml_path, text).map_err(|e| SiteError::Sidecar {
        path: toml_path.clone(),
        what: e.to_string(),
    })?;
    Ok(yaml)
}

/// Reads a site from its YAML path. The sidecar is the YAML path with extension `.toml`;
/// a map without one (a plain ROS map) gets the file stem as its name and a home at the
/// free cell nearest the map's centre, with no other marks.
///
/// # Errors
/// Map errors as [`map_server::read`]; a sidecar that is not valid TOML or has unknown or
/// missing keys (the message carries its line and column), or marks outside the map.
pub fn load_site(yaml_path: &Path) -> Result<Site, SiteError> {
    let world = map_server::read(yaml_path)?;
    let toml_path = yaml_path.with_extension("toml");
    let stem = yaml_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let sidecar_err = |what: String| SiteError::Sidecar {
        path: toml_path.clone(),
        what,
    };
    if !toml_path.exists() {
        let home = nearest_free_to_centre(&world).ok_or_else(|| {
            sidecar_err("no sidecar and the map has no free cell for a home point".into())
        })?;
        return Ok(Site {
            name: stem,
            generated: None,
            world,
            marks: Marks::home_only(home),
        });
    }
    let text = std::fs::read_to_string(&toml_path).map_err(|e| sidecar_err(e.to_string()))?;
    let sidecar: Sidecar = toml::from_str(&text).map_err(|e| sidecar_err(e.to_string()))?;
    validate_marks(&world, &sidecar.marks).map_err(sidecar_err)?;
    Ok(Site {
        name: sidecar.name,
        generated: sidecar.generated,
        world,
        marks: sidecar.marks,
    })
}

/// Checks that every mark lies on the map and object ids are unique.
fn validate_marks(world: &World, marks: &Marks) -> Result<(), String> {
    let [ox, oy] = world.origin_m();
    let [sx, sy] = world.size_m();
    let inside = |x: f64, y: f64| (ox..ox + sx).contains(&x) && (oy..oy + sy).contains(&y);
    if !inside(marks.home.x_m, marks.home.y_m) {
        return Err(format!(
            "marks.home ({}, {}) is outside the map",
            marks.home.x_m, marks.home.y_m
        ));
    }
    for (i, d) in marks.docks.iter().enumerate() {
        if !inside(d.x_m, d.y_m) {
            return Err(format!(
                "marks.docks[{i}] ({}, {}) is outside the map",
                d.x_m, d.y_m
            ));
        }
    }
    for (i, p) in marks.starts.iter().enumerate() {
        if !inside(p.x_m, p.y_m) {
            return Err(format!(
                "marks.starts[{i}] ({}, {}) is outside the map",
                p.x_m, p.y_m
            ));
        }
    }
    let mut ids = std::collections::BTreeSet::new();
    for (i, o) in marks.objects.iter().enumerate() {
        if !inside(o.x_m, o.y_m) {
            return Err(format!(
                "marks.objects[{i}] ({}, {}) is outside the map",
                o.x_m, o.y_m
            ));
        }
        if !(o.radius_m > 0.0 && o.height_m > 0.0) {
            return Err(format!(
                "marks.objects[{i}]: radius_m and height_m must be > 0"
            ));
        }
        if !ids.insert(o.id) {
            return Err(format!("marks.objects[{i}]: duplicate id {}", o.id));
        }
    }
    for (i, z) in marks.danger_zones.iter().enumerate() {
        if !(z.min_x_m < z.max_x_m && z.min_y_m < z.max_y_m) {
            return Err(format!("marks.danger_zones[{i}]: min must be below max"));
        }
    }
    Ok(())
}

fn nearest_free_to_centre(world: &World) -> Option<meshslam_slam::Pose2> {
    let (cx, cy) = ((world.width() / 2) as i64, (world.height() / 2) as i64);
    let mut best: Option<(i64, i64, i64)> = None;
    for (i, c) in world.cells().iter().enumerate() {
        if !c.is_traversable() {
            continue;
        }
        let (x, y) = ((i % world.width()) as i64, (i / world.width()) as i64);
        let d = (x - cx).pow(2) + (y - cy).pow(2);
        if best.is_none_or(|(bd, _, _)| d < bd) {
            best = Some((d, x, y));
        }
    }
    best.map(|(_, x, y)| {
        let [px, py] = world.cell_centre_m(x, y);
        meshslam_slam::Pose2::new(px, py, 0.0)
    })
}
