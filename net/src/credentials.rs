//! Fleet credentials for the secured mode: a fleet certificate authority, one certificate per
//! fleet member, and the access-control policy every member enforces, written as folders.
//!
//! Layout written by [`create`] under the output folder:
//!
//! ```text
//! ca/ca.pem, ca/ca.key          the fleet CA (keep ca.key off the robots in a real deployment)
//! coordinator/                  ca.pem, cert.pem, key.pem, acl.json5
//! robot-{id}/ ...               one folder per robot, same four files
//! observer/ ...                 read-only member (recorders, dashboards)
//! ```
//!
//! Each member folder is what one process needs (`--secure DIR`): the CA that signs every fleet
//! certificate, its own certificate (the common name names the member, which the policy keys on),
//! its private key, and the fleet's policy. Certificates carry both server and client usage, since
//! a peer both listens and connects, and the given subject alternative names (by default
//! `localhost`, `127.0.0.1` and `::1`, for fleets on one machine).

use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, CertifiedIssuer, DnType, ExtendedKeyUsagePurpose, IsCa, KeyPair,
    KeyUsagePurpose,
};

pub use crate::secure::{ACL_FILE, CA_FILE, CERT_FILE, KEY_FILE};
use crate::secure::{FleetPolicy, Member};

/// Why credentials could not be created.
#[derive(Debug, thiserror::Error)]
pub enum CredentialError {
    #[error("cannot create certificate for {who}: {reason}")]
    Certificate { who: String, reason: String },
    #[error("cannot write {path}: {reason}")]
    Write { path: String, reason: String },
}

/// The subject alternative names used when none are given: a fleet on one machine.
pub fn default_names() -> Vec<String> {
    vec!["localhost".into(), "127.0.0.1".into(), "::1".into()]
}

/// Create the fleet CA, a folder per member (coordinator, each robot, an observer) and the policy.
/// Returns the member folders by member name.
pub fn create(
    out: &Path,
    policy: &FleetPolicy,
    alt_names: &[String],
) -> Result<Vec<(Member, PathBuf)>, CredentialError> {
    let ca = new_ca(&policy.fleet)?;
    let ca_pem = ca.as_ref().pem();
    write(&out.join("ca").join(CA_FILE), &ca_pem)?;
    write(&out.join("ca").join("ca.key"), &ca.key().serialize_pem())?;
    let acl = policy.acl_json5();
    let mut folders = Vec::new();
    for member in policy.members() {
        let dir = out.join(member.common_name());
        let (cert, key) = new_member_cert(&ca, &member.common_name(), alt_names)?;
        write(&dir.join(CA_FILE), &ca_pem)?;
        write(&dir.join(CERT_FILE), &cert)?;
        write(&dir.join(KEY_FILE), &key)?;
        write(&dir.join(ACL_FILE), &acl)?;
        folders.push((member, dir));
    }
    Ok(folders)
}

fn cert_error(who: &str) -> impl Fn(rcgen::Error) -> CredentialError + '_ {
    move |e| CredentialError::Certificate { who: who.to_string(), reason: e.to_string() }
}

fn new_ca(fleet: &str) -> Result<CertifiedIssuer<'static, KeyPair>, CredentialError> {
    let who = "the fleet CA";
    let mut params = CertificateParams::new(Vec::<String>::new()).map_err(cert_error(who))?;
    params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    params.distinguished_name.push(DnType::CommonName, format!("qfleet {fleet} CA"));
    params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    let key = KeyPair::generate().map_err(cert_error(who))?;
    CertifiedIssuer::self_signed(params, key).map_err(cert_error(who))
}

/// A member certificate and its key, both PEM.
fn new_member_cert(
    ca: &CertifiedIssuer<'static, KeyPair>,
    common_name: &str,
    alt_names: &[String],
) -> Result<(String, String), CredentialError> {
    let mut params = CertificateParams::new(alt_names.to_vec()).map_err(cert_error(common_name))?;
    params.distinguished_name.push(DnType::CommonName, common_name);
    params.use_authority_key_identifier_extension = true;
    params.key_usages = vec![KeyUsagePurpose::DigitalSignature, KeyUsagePurpose::KeyEncipherment];
    params.extended_key_usages =
        vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
    let key = KeyPair::generate().map_err(cert_error(common_name))?;
    let cert = params.signed_by(&key, ca).map_err(cert_error(common_name))?;
    Ok((cert.pem(), key.serialize_pem()))
}

fn write(path: &Path, text: &str) -> Result<(), CredentialError> {
    let fail = |e: std::io::Error| CredentialError::Write {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(fail)?;
    }
    std::fs::write(path, text).map_err(fail)?;
    restrict_if_key(path).map_err(fail)
}

#[cfg(unix)]
fn restrict_if_key(path: &Path) -> std::io::Result<()> {
    use std::os::unix::fs::PermissionsExt;
    if path.extension().is_some_and(|e| e == "key") || path.file_name().is_some_and(|n| n == KEY_FILE) {
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600))?;
    }
    Ok(())
}

#[cfg(not(unix))]
fn restrict_if_key(_path: &Path) -> std::io::Result<()> {
    Ok(())
}
