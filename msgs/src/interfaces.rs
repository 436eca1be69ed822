//! The vendored `.msg` files: verbatim texts and RIHS01 hashes, looked up by ROS type name.
//!
//! The table is generated at build time from `msgs/interfaces/` (see `build.rs` and
//! `interfaces/VERSIONS.md` for where each file came from).

/// One vendored interface definition.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InterfaceFile {
    /// ROS package, e.g. `sensor_msgs`.
    pub package: &'static str,
    /// Type name within the package, e.g. `PointCloud2`.
    pub name: &'static str,
    /// The `.msg` text exactly as shipped by the package.
    pub text: &'static str,
    /// `RIHS01_<sha256 hex>` from the package's rosidl type description.
    pub type_hash: &'static str,
}

impl InterfaceFile {
    /// `pkg/msg/Name`, the form ROS 2 uses on the wire and in bags.
    pub fn type_name(&self) -> String {
        format!("{}/msg/{}", self.package, self.name)
    }
}

include!(concat!(env!("OUT_DIR"), "/interfaces.rs"));

/// Looks up a vendored interface by `pkg/msg/Name` or `pkg/Name`.
pub fn lookup(type_name: &str) -> Option<&'static InterfaceFile> {
    let (package, name) = split_type_name(type_name)?;
    ALL.iter()
        .copied()
        .find(|f| f.package == package && f.name == name)
}

/// Splits `pkg/msg/Name` or `pkg/Name` into `(pkg, Name)`; `None` for anything else.
pub fn split_type_name(type_name: &str) -> Option<(&str, &str)> {
    let mut parts = type_name.split('/');
    let package = parts.next()?;
    let second = parts.next()?;
    let (name, rest) = match parts.next() {
        Some(name) if second == "msg" => (name, parts.next()),
        Some(_) => return None,
        None => (second, None),
    };
    let ident =
        |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_');
    (rest.is_none() && ident(package) && ident(name)).then_some((package, name))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_file_has_a_rihs01_hash() {
        assert_eq!(
            ALL.len(),
            crate::any::supported_type_names().len(),
            "one .msg per supported type"
        );
        for f in ALL {
            assert!(
                f.type_hash.starts_with("RIHS01_"),
                "{}: {}",
                f.name,
                f.type_hash
            );
            assert_eq!(f.type_hash.len(), 7 + 64, "{}", f.name);
            assert!(!f.text.is_empty());
        }
    }

    #[test]
    fn lookup_accepts_both_spellings_and_rejects_garbage() {
        assert_eq!(
            lookup("sensor_msgs/msg/PointCloud2").map(|f| f.name),
            Some("PointCloud2")
        );
        assert_eq!(lookup("std_msgs/Header").map(|f| f.name), Some("Header"));
        assert!(lookup("sensor_msgs/srv/PointCloud2").is_none());
        assert!(lookup("PointCloud2").is_none());
        assert!(lookup("a/msg/b/c").is_none());
        assert!(lookup("nope_msgs/msg/Nope").is_none());
    }

    #[test]
    fn known_hash_matches_the_published_one() {
        // Published in sensor_msgs 5.3.6 (Jazzy), PointCloud2.json.
        assert_eq!(
            lookup("sensor_msgs/msg/PointCloud2").map(|f| f.type_hash),
            Some("RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5")
        );
    }
}
