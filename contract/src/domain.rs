//! The one file of an iceoryx2 domain that other users can reach, and what the launcher does
//! about it.
//!
//! iceoryx2 0.10 keeps a domain's node and service files owner-only, but its global management
//! segment, `/dev/shm/<domain><hash>_node.0_10_0.global_mgmt` (16 bytes: a version and the node
//! counter), is created with global access, mode 0666
//! (`GlobalManagementSegment::open_or_create` asks its dynamic storage for
//! `enable_global_access(true)`), under a predictable name, and outlives every run. Its config
//! chooses only where and under which name (`global.prefix`, the root path hashed into the name,
//! `node.global_mgmt_suffix`), never the mode. Another local user who writes into it, or creates
//! it before the domain's first node, makes every later node of the domain fail with
//! `UnableToGenerateUniqueNodeId`.
//!
//! So the launcher, before it starts anything, refuses a management file of its domain that
//! another user owns (naming it and what to do: [`DomainFileError::Foreign`]), and takes global
//! access away from its own ([`secure_management_files`]: mode 0600), which keeps others from
//! writing into it from then on. What stays open: a process of another user that opened the
//! file in the moment between iceoryx2 creating it and the launcher tightening it keeps its
//! descriptor (ARCHITECTURE.md, "Trust model").

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// The mode the launcher leaves a management file of its own with: owner read and write.
pub const SECURE_MODE: u32 = 0o600;

/// A management file that a launch in this domain must not use.
#[derive(Debug, thiserror::Error)]
pub enum DomainFileError {
    /// Another user owns it.
    #[error(
        "{path} belongs to another user (uid {owner}; this launch runs as uid {me}): it is iceoryx2's \
         management file of domain {domain:?}, and whoever owns it can stop every launch in that domain \
         (UnableToGenerateUniqueNodeId). Remove it as its owner or as root (rm {path}) while nothing runs in \
         the domain, or fly in another domain (--domain NAME)"
    )]
    Foreign {
        /// The file.
        path: String,
        /// The domain.
        domain: String,
        /// Its owner's uid.
        owner: u32,
        /// This process's effective uid.
        me: u32,
    },
    /// Something other than a regular file sits under its name.
    #[error(
        "{path} is not a regular file: it stands where iceoryx2's management file of domain {domain:?} \
         belongs. Remove it (rm {path}) while nothing runs in the domain, or fly in another domain (--domain NAME)"
    )]
    NotAFile {
        /// The entry.
        path: String,
        /// The domain.
        domain: String,
    },
    /// The file or its directory could not be inspected or changed.
    #[error("{what} {path}: {source}")]
    Io {
        /// What was being done.
        what: &'static str,
        /// The file or directory.
        path: String,
        /// Why it failed.
        source: std::io::Error,
    },
}

/// True when `file_name` is a management file of `domain`: the domain (iceoryx2's prefix), the
/// 40 hexadecimal digits of the root path's hash, `_node.`, the iceoryx2 version and the suffix.
/// Another domain whose name starts with this one's does not match: the hash must follow at once.
pub fn is_management_file(file_name: &str, domain: &str) -> bool {
    let suffix = format!("_node.{}.global_mgmt", crate::services::ICEORYX2_VERSION.replace('.', "_"));
    file_name
        .strip_prefix(domain)
        .and_then(|rest| rest.strip_suffix(&suffix))
        .is_some_and(|hash| hash.len() == 40 && hash.bytes().all(|b| b.is_ascii_hexdigit()))
}

/// The management files of `domain` in `dir` ([`SHM_DIR`] in a launch).
pub fn management_files(dir: &Path, domain: &str) -> Result<Vec<PathBuf>, DomainFileError> {
    let io = |source| DomainFileError::Io { what: "list", path: dir.display().to_string(), source };
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let entry = entry.map_err(io)?;
        if entry.file_name().to_str().is_some_and(|name| is_management_file(name, domain)) {
            found.push(entry.path());
        }
    }
    found.sort();
    Ok(found)
}

/// Refuses a management file of `domain` in `dir` that another user owns or that is not a
/// regular file; takes group and other access away from this user's own. Returns the files
/// whose mode it tightened.
pub fn secure_management_files(dir: &Path, domain: &str) -> Result<Vec<PathBuf>, DomainFileError> {
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    let mut tightened = Vec::new();
    for path in management_files(dir, domain)? {
        let shown = path.display().to_string();
        // Not followed: a link planted under the name is refused, not chmod-ed through.
        let meta = std::fs::symlink_metadata(&path).map_err(|source| DomainFileError::Io {
            what: "inspect",
            path: shown.clone(),
            source,
        })?;
        if !meta.file_type().is_file() {
            return Err(DomainFileError::NotAFile { path: shown, domain: domain.into() });
        }
        if meta.uid() != me {
            return Err(DomainFileError::Foreign {
                path: shown,
                domain: domain.into(),
                owner: meta.uid(),
                me,
            });
        }
        if meta.mode() & 0o077 != 0 {
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(SECURE_MODE)).map_err(
                |source| DomainFileError::Io { what: "restrict the mode of", path: shown, source },
            )?;
            tightened.push(path);
        }
    }
    Ok(tightened)
}

#[cfg(test)]
mod tests {
    use super::*;

    const HASH: &str = "9204dd183d1c4d8e1ff592a30766ffa6765aa8b5";

    #[test]
    fn only_the_domains_own_management_file_matches() {
        let check = |name: &str, domain: &str, expected: bool| {
            assert_eq!(is_management_file(name, domain), expected, "{name} in {domain}");
        };
        check(&format!("rlilc_{HASH}_node.0_10_0.global_mgmt"), "rlilc_", true);
        check(&format!("rlilc_x{HASH}_node.0_10_0.global_mgmt"), "rlilc_", false);
        check(&format!("rlilc_x{HASH}_node.0_10_0.global_mgmt"), "rlilc_x", true);
        check(&format!("rlilc_{HASH}_node.0_9_0.global_mgmt"), "rlilc_", false);
        check(&format!("rlilc_{}_node.0_10_0.global_mgmt", &HASH[1..]), "rlilc_", false);
        check(&format!("rlilc_{HASH}_node.0_10_0.global_mgmt.tmp"), "rlilc_", false);
        check(&format!("iox2_{HASH}_node.0_10_0.global_mgmt"), "rlilc_", false);
    }

    #[test]
    fn an_own_file_is_tightened_and_a_link_is_refused() {
        let dir = std::env::temp_dir().join(format!("rlilc-domain-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join(format!("dom_{HASH}_node.0_10_0.global_mgmt"));
        std::fs::write(&file, [0u8; 16]).unwrap();
        std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o666)).unwrap();
        std::fs::write(dir.join("other_file"), b"").unwrap();
        assert_eq!(secure_management_files(&dir, "dom_").unwrap(), std::slice::from_ref(&file));
        assert_eq!(std::fs::metadata(&file).unwrap().mode() & 0o777, SECURE_MODE);
        assert!(secure_management_files(&dir, "dom_").unwrap().is_empty(), "once is enough");
        let link = dir.join(format!("lnk_{HASH}_node.0_10_0.global_mgmt"));
        std::os::unix::fs::symlink(&file, &link).unwrap();
        let e = secure_management_files(&dir, "lnk_").unwrap_err().to_string();
        assert!(e.contains("not a regular file") && e.contains("--domain"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
