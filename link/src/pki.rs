//! `rlilc link keys DIR`: the link's own certificate authority and the two key pairs it signs,
//! one for the vehicle and one for the ground station, under the names the link reads by
//! default ([`KeyFiles`]).
//!
//! The authority signs exactly these two certificates and its private key is never written: once
//! they are signed it is dropped, so nobody (not even whoever holds the directory) can issue a
//! third certificate that the two sides would trust. New keys are a new authority
//! (`--force`), which replaces both pairs at once. Keys are ECDSA P-256, signed on ring, the
//! crypto backend of Zenoh's rustls.

use crate::Side;
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose, SanType,
};
use std::io::Write;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// The key directory the link reads when none is given (`--link-keys`), relative to the
/// working directory, and the one `rlilc link keys` writes by default.
pub const DEFAULT_DIR: &str = "link-keys";

/// How long the certificates are valid [days]; `rlilc link keys --force` makes new ones.
pub const VALID_DAYS: i64 = 5 * 365;

/// How far back a certificate's validity starts [days], so that a ground station whose clock is
/// behind the vehicle's still accepts a pair made on the vehicle a moment ago.
const BACKDATE_DAYS: i64 = 1;

/// The common name (CN) of a side's certificate: the name by which the other side's access
/// control knows it (`security::access_control`).
pub fn common_name(side: Side) -> &'static str {
    match side {
        Side::Vehicle => "rlilc-vehicle",
        Side::Ground => "rlilc-ground",
    }
}

/// The files of a key directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyFiles {
    /// The authority's certificate, which both sides trust (`ca.pem`).
    pub ca: PathBuf,
    /// Each side's certificate (`vehicle.pem`, `ground.pem`).
    pub vehicle_cert: PathBuf,
    /// Each side's private key (`vehicle.key`, `ground.key`): secret, mode 0600.
    pub vehicle_key: PathBuf,
    /// The ground station's certificate.
    pub ground_cert: PathBuf,
    /// The ground station's private key.
    pub ground_key: PathBuf,
}

impl KeyFiles {
    /// The file names in `dir`.
    pub fn in_dir(dir: &Path) -> Self {
        Self {
            ca: dir.join("ca.pem"),
            vehicle_cert: dir.join("vehicle.pem"),
            vehicle_key: dir.join("vehicle.key"),
            ground_cert: dir.join("ground.pem"),
            ground_key: dir.join("ground.key"),
        }
    }

    /// A side's certificate and private key.
    pub fn pair(&self, side: Side) -> (&Path, &Path) {
        match side {
            Side::Vehicle => (&self.vehicle_cert, &self.vehicle_key),
            Side::Ground => (&self.ground_cert, &self.ground_key),
        }
    }

    fn all(&self) -> [&Path; 5] {
        [&self.ca, &self.vehicle_cert, &self.vehicle_key, &self.ground_cert, &self.ground_key]
    }

    /// What a side needs of the directory, checked before Zenoh reads it: each file there, and
    /// the private key readable by its owner only (as ssh insists: a key others can read is
    /// not a secret any more). The error names the file and what to do.
    pub fn check_for(&self, side: Side) -> Result<(), String> {
        let (cert, key) = self.pair(side);
        for file in [self.ca.as_path(), cert, key] {
            if !file.is_file() {
                return Err(format!(
                    "the link's {} side needs {} (make the keys with `rlilc link keys DIR`, copy ca.pem, {}.pem and \
                     {}.key to this host, and point --link-keys at them; docs/GROUND.md)",
                    side.name(),
                    file.display(),
                    side.name(),
                    side.name()
                ));
            }
        }
        let mode =
            std::fs::metadata(key).map_err(|e| format!("{}: {e}", key.display()))?.permissions().mode();
        if mode & 0o077 != 0 {
            return Err(format!(
                "{} is readable by others (mode {:04o}): a private key must be the owner's alone; chmod 600 it",
                key.display(),
                mode & 0o7777
            ));
        }
        Ok(())
    }
}

/// Why keys were not made.
#[derive(Debug, thiserror::Error)]
pub enum KeysError {
    /// A key file is there already and `--force` was not given.
    #[error("{0} exists: keys are not replaced unless --force (which makes a new authority and both pairs)")]
    Exists(PathBuf),
    /// Generating or signing failed.
    #[error("make the {what}: {source}")]
    Generate {
        /// Which certificate or key.
        what: &'static str,
        /// rcgen's reason.
        source: rcgen::Error,
    },
    /// Writing failed.
    #[error("write {path}: {source}")]
    Write {
        /// The file or directory.
        path: PathBuf,
        /// The system's reason.
        source: std::io::Error,
    },
}

/// Makes a new authority and the two pairs in `dir` (created, mode 0700, if missing), every
/// file mode 0600. Refuses to replace any existing key file unless `force`.
pub fn make_keys(dir: &Path, force: bool) -> Result<KeyFiles, KeysError> {
    let files = KeyFiles::in_dir(dir);
    if !force && let Some(existing) = files.all().into_iter().find(|f| f.exists()) {
        return Err(KeysError::Exists(existing.to_path_buf()));
    }
    let write_err = |path: &Path| {
        let path = path.to_path_buf();
        move |source| KeysError::Write { path, source }
    };
    if !dir.is_dir() {
        std::fs::DirBuilder::new().recursive(true).mode(0o700).create(dir).map_err(write_err(dir))?;
    }
    let generate = |what| move |source| KeysError::Generate { what, source };

    let now = time::OffsetDateTime::now_utc();
    let validity = |params: &mut CertificateParams| {
        params.not_before = now - time::Duration::days(BACKDATE_DAYS);
        params.not_after = now + time::Duration::days(VALID_DAYS);
    };
    let ca_key = KeyPair::generate().map_err(generate("authority's key"))?;
    let mut ca = CertificateParams::default();
    ca.distinguished_name = rcgen::DistinguishedName::new();
    ca.distinguished_name.push(DnType::CommonName, "rlilc link authority");
    // It signs end entities only: no intermediate authority below it.
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    validity(&mut ca);
    let ca_cert = ca.self_signed(&ca_key).map_err(generate("authority's certificate"))?;
    let issuer = Issuer::new(ca, ca_key);

    write_secret(&files.ca, ca_cert.pem().as_bytes(), force).map_err(write_err(&files.ca))?;
    for side in [Side::Vehicle, Side::Ground] {
        let name = common_name(side);
        let key = KeyPair::generate().map_err(generate("key pair"))?;
        let mut params = CertificateParams::default();
        params.distinguished_name = rcgen::DistinguishedName::new();
        params.distinguished_name.push(DnType::CommonName, name);
        params.subject_alt_names =
            vec![SanType::DnsName(name.try_into().map_err(generate("certificate's name"))?)];
        params.is_ca = IsCa::ExplicitNoCa;
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        // Either side may listen or connect: each certificate serves as both.
        params.extended_key_usages =
            vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        params.use_authority_key_identifier_extension = true;
        validity(&mut params);
        let cert = params.signed_by(&key, &issuer).map_err(generate("certificate"))?;
        let (cert_path, key_path) = files.pair(side);
        write_secret(cert_path, cert.pem().as_bytes(), force).map_err(write_err(cert_path))?;
        write_secret(key_path, key.serialize_pem().as_bytes(), force).map_err(write_err(key_path))?;
    }
    Ok(files)
}

/// Writes a new file of mode 0600 (an old one, with `replace`, is removed first, so that its
/// mode or a link in its place does not carry over).
fn write_secret(path: &Path, bytes: &[u8], replace: bool) -> std::io::Result<()> {
    if replace {
        match std::fs::remove_file(path) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
            _ => {}
        }
    }
    let mut file = std::fs::OpenOptions::new().write(true).create_new(true).mode(0o600).open(path)?;
    file.write_all(bytes)?;
    file.sync_all()
}

/// `rlilc link keys`.
#[derive(Debug, Clone, PartialEq, Eq, clap::Args)]
pub struct KeysArgs {
    /// The directory to write (created if missing): ca.pem, vehicle.pem, vehicle.key,
    /// ground.pem, ground.key. The vehicle needs ca.pem and vehicle.*, the ground station
    /// ca.pem and ground.*.
    #[arg(value_name = "DIR", default_value = DEFAULT_DIR)]
    pub dir: PathBuf,

    /// Replace existing keys: a new authority and both pairs (the old ones stop working together
    /// with the new ones, so copy the new files to both hosts).
    #[arg(long)]
    pub force: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("rlilc-pki-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn keys_are_made_owner_only_and_never_replaced_without_force() {
        let dir = temp_dir("make");
        let files = make_keys(&dir, false).unwrap();
        for file in files.all() {
            let mode = std::fs::metadata(file).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o600, "{}", file.display());
        }
        assert_eq!(std::fs::metadata(&dir).unwrap().permissions().mode() & 0o777, 0o700);
        for side in [Side::Vehicle, Side::Ground] {
            files.check_for(side).unwrap();
        }
        let pem = std::fs::read_to_string(&files.ground_key).unwrap();
        assert!(pem.starts_with("-----BEGIN PRIVATE KEY-----"), "{pem}");

        let before = std::fs::read(&files.vehicle_key).unwrap();
        let err = make_keys(&dir, false).unwrap_err();
        assert!(err.to_string().contains("ca.pem exists") && err.to_string().contains("--force"), "{err}");
        assert_eq!(std::fs::read(&files.vehicle_key).unwrap(), before, "untouched");
        make_keys(&dir, true).unwrap();
        assert_ne!(std::fs::read(&files.vehicle_key).unwrap(), before, "a new pair");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_missing_file_or_a_key_others_can_read_is_named() {
        let dir = temp_dir("check");
        let files = make_keys(&dir, false).unwrap();
        std::fs::set_permissions(&files.vehicle_key, std::fs::Permissions::from_mode(0o644)).unwrap();
        let err = files.check_for(Side::Vehicle).unwrap_err();
        assert!(err.contains("vehicle.key is readable by others (mode 0644)"), "{err}");
        files.check_for(Side::Ground).unwrap();
        std::fs::remove_file(&files.ground_cert).unwrap();
        let err = files.check_for(Side::Ground).unwrap_err();
        assert!(err.contains("ground.pem") && err.contains("rlilc link keys"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
