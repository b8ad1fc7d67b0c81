//! Trainer weights signed end to end (issue #17): the trainer signs every
//! [`ModelWeights`] it publishes with an Ed25519 key that only it holds, and
//! reid applies only weights that carry a valid signature from that key.
//!
//! The access control stops other logins from publishing or answering on the
//! weights key, but it cannot tell a trainer from whoever holds the trainer's
//! password, and it does not reach a snapshot on disk. The signature covers the
//! architecture, the **version** and every tensor, so nobody without the key
//! can make weights reid takes, nor a huge version that would lock the real
//! trainer's updates out (reid only moves to newer versions).
//!
//! Keys are files in the formats `openssl genpkey -algorithm ed25519` writes
//! (`deploy/make-weights-key.sh`): the private key as PKCS#8 PEM
//! (`-----BEGIN PRIVATE KEY-----`), the public key as SubjectPublicKeyInfo PEM
//! (`-----BEGIN PUBLIC KEY-----`).
//!
//! What is signed: a domain string, then the SHA-256 of the weights' contents
//! with every field length-prefixed (so no two different weights hash alike by
//! moving bytes between fields). The xxh3 checksum is not what is signed: it
//! catches corruption, not forgery.

use std::path::{Path, PathBuf};

use base64::Engine as _;
use ring::signature::{Ed25519KeyPair, KeyPair as _, UnparsedPublicKey, ED25519};

use crate::messages::{ModelWeights, TensorDtype};

/// Bumped if what is signed ever changes, so an old signature cannot be read as a new one.
const DOMAIN: &[u8] = b"rpf-model-weights-ed25519-v1\0";
/// DER prefix of an Ed25519 SubjectPublicKeyInfo: SEQUENCE { SEQUENCE { OID 1.3.101.112 }, BIT STRING (32 bytes) }.
const SPKI_PREFIX: [u8; 12] = [0x30, 0x2a, 0x30, 0x05, 0x06, 0x03, 0x2b, 0x65, 0x70, 0x03, 0x21, 0x00];

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum SignatureError {
    #[error("weights key {path}: {reason}")]
    Key { path: PathBuf, reason: String },
    #[error("weights version {version} are not signed; reid trusts only weights signed by key {trusted:016x}")]
    Unsigned { version: u64, trusted: u64 },
    #[error("weights version {version} are signed by key {signer:016x}; reid trusts only key {trusted:016x}")]
    OtherKey { version: u64, signer: u64, trusted: u64 },
    #[error("weights version {version}: the signature of key {trusted:016x} does not match their contents (forged or altered)")]
    Invalid { version: u64, trusted: u64 },
}

/// The trainer's half: signs weights before they are published.
pub struct WeightsSigner {
    key: Ed25519KeyPair,
    id: u64,
}

/// reid's half: the trainer's public key.
#[derive(Debug, Clone)]
pub struct WeightsVerifier {
    public: [u8; 32],
    id: u64,
}

impl std::fmt::Debug for WeightsSigner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WeightsSigner").field("key_id", &format_args!("{:016x}", self.id)).finish_non_exhaustive()
    }
}

/// A short name of a public key for logs and the `signer` field: the first 8 bytes of its SHA-256.
pub fn key_id(public: &[u8]) -> u64 {
    let d = ring::digest::digest(&ring::digest::SHA256, public);
    u64::from_be_bytes(d.as_ref()[..8].try_into().expect("a SHA-256 is 32 bytes"))
}

/// The DER body of the one PEM block labelled `label` in `text`.
fn pem_block(text: &str, label: &str) -> Result<Vec<u8>, String> {
    let begin = format!("-----BEGIN {label}-----");
    let end = format!("-----END {label}-----");
    let start = text.find(&begin).ok_or_else(|| format!("no \"{begin}\" block"))? + begin.len();
    let stop = text[start..].find(&end).ok_or_else(|| format!("no \"{end}\" after \"{begin}\""))? + start;
    let body: String = text[start..stop].chars().filter(|c| !c.is_whitespace()).collect();
    base64::engine::general_purpose::STANDARD.decode(body).map_err(|e| format!("the {label} block is not base64: {e}"))
}

fn read_key_file(path: &Path) -> Result<String, SignatureError> {
    std::fs::read_to_string(path).map_err(|e| SignatureError::Key { path: path.to_path_buf(), reason: e.to_string() })
}

impl WeightsSigner {
    /// Reads an Ed25519 private key (PKCS#8 PEM).
    pub fn from_pem_file(path: &Path) -> Result<WeightsSigner, SignatureError> {
        let err = |reason: String| SignatureError::Key { path: path.to_path_buf(), reason };
        let der = pem_block(&read_key_file(path)?, "PRIVATE KEY").map_err(err)?;
        Self::from_pkcs8(&der).map_err(err)
    }

    /// From a PKCS#8 document (v1 as openssl writes it, or v2 with the public key).
    pub fn from_pkcs8(der: &[u8]) -> Result<WeightsSigner, String> {
        let key = Ed25519KeyPair::from_pkcs8_maybe_unchecked(der).map_err(|e| format!("not an Ed25519 PKCS#8 private key ({e})"))?;
        let id = key_id(key.public_key().as_ref());
        Ok(WeightsSigner { key, id })
    }

    /// A new random key (tests, and a trainer that makes its own for a single host).
    pub fn generate() -> WeightsSigner {
        let rng = ring::rand::SystemRandom::new();
        let der = Ed25519KeyPair::generate_pkcs8(&rng).expect("the system's random source");
        Self::from_pkcs8(der.as_ref()).expect("a key ring just made")
    }

    pub fn key_id(&self) -> u64 {
        self.id
    }

    /// The matching public key.
    pub fn verifier(&self) -> WeightsVerifier {
        let public: [u8; 32] = self.key.public_key().as_ref().try_into().expect("an Ed25519 public key is 32 bytes");
        WeightsVerifier { public, id: self.id }
    }

    /// Sets `w.signer` and `w.signature` over its contents as they are now.
    pub fn sign(&self, w: &mut ModelWeights) {
        w.signer = self.id;
        w.signature = self.key.sign(&signed_message(w)).as_ref().to_vec();
    }
}

impl WeightsVerifier {
    /// Reads an Ed25519 public key (SubjectPublicKeyInfo PEM, as `openssl pkey -pubout` writes it).
    pub fn from_pem_file(path: &Path) -> Result<WeightsVerifier, SignatureError> {
        let err = |reason: String| SignatureError::Key { path: path.to_path_buf(), reason };
        let der = pem_block(&read_key_file(path)?, "PUBLIC KEY").map_err(err)?;
        match der.strip_prefix(&SPKI_PREFIX[..]) {
            Some(raw) if raw.len() == 32 => {
                let public: [u8; 32] = raw.try_into().expect("checked: 32 bytes");
                Ok(WeightsVerifier { public, id: key_id(&public) })
            }
            _ => Err(err(format!("not an Ed25519 public key ({} bytes of DER; Ed25519's is 44)", der.len()))),
        }
    }

    pub fn key_id(&self) -> u64 {
        self.id
    }

    /// Ok when `w` carries this key's signature over exactly its contents.
    pub fn verify(&self, w: &ModelWeights) -> Result<(), SignatureError> {
        let (version, trusted) = (w.version, self.id);
        if w.signature.is_empty() {
            return Err(SignatureError::Unsigned { version, trusted });
        }
        if w.signer != self.id {
            return Err(SignatureError::OtherKey { version, signer: w.signer, trusted });
        }
        UnparsedPublicKey::new(&ED25519, &self.public).verify(&signed_message(w), &w.signature).map_err(|_| SignatureError::Invalid { version, trusted })
    }
}

/// The bytes a signature is made over: [`DOMAIN`] and the SHA-256 of the contents.
fn signed_message(w: &ModelWeights) -> Vec<u8> {
    let mut h = ring::digest::Context::new(&ring::digest::SHA256);
    let mut field = |bytes: &[u8]| {
        h.update(&(bytes.len() as u64).to_le_bytes());
        h.update(bytes);
    };
    field(w.architecture.as_bytes());
    field(&w.version.to_le_bytes());
    field(&(w.tensors.len() as u64).to_le_bytes());
    for t in &w.tensors {
        field(t.name.as_bytes());
        let shape: Vec<u8> = t.shape.iter().flat_map(|d| d.to_le_bytes()).collect();
        field(&shape);
        field(match t.dtype {
            TensorDtype::F32 => b"f32",
        });
        field(&t.data);
    }
    let digest = h.finish();
    [DOMAIN, digest.as_ref()].concat()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::NamedTensor;

    fn weights(version: u64) -> ModelWeights {
        let data: Vec<u8> = (0..24u8).collect();
        ModelWeights::checksummed(version, "osnet_x0_25", vec![NamedTensor { name: "conv5.0.weight".into(), shape: vec![2, 3], dtype: TensorDtype::F32, data }])
    }

    #[test]
    fn signed_weights_verify_and_any_change_breaks_the_signature() {
        let signer = WeightsSigner::generate();
        let verifier = signer.verifier();
        let mut w = weights(7);
        signer.sign(&mut w);
        assert_eq!(w.signature.len(), 64);
        assert_eq!(verifier.verify(&w), Ok(()));

        let trusted = verifier.key_id();
        let mut tensor = w.clone();
        tensor.tensors[0].data[5] ^= 1;
        tensor.checksum = tensor.compute_checksum(); // a forger fixes the checksum; the signature still fails
        assert_eq!(verifier.verify(&tensor), Err(SignatureError::Invalid { version: 7, trusted }));
        let mut version = w.clone();
        version.version = u64::MAX;
        assert_eq!(verifier.verify(&version), Err(SignatureError::Invalid { version: u64::MAX, trusted }));
        let mut shape = w.clone();
        shape.tensors[0].shape = vec![3, 2];
        assert!(verifier.verify(&shape).is_err());
        let mut name = w.clone();
        name.tensors[0].name = "conv5.0.weigh".into();
        assert!(verifier.verify(&name).is_err());
    }

    #[test]
    fn unsigned_weights_and_other_keys_are_refused_by_name() {
        let verifier = WeightsSigner::generate().verifier();
        let trusted = verifier.key_id();
        assert_eq!(verifier.verify(&weights(3)), Err(SignatureError::Unsigned { version: 3, trusted }));
        let other = WeightsSigner::generate();
        let mut w = weights(4);
        other.sign(&mut w);
        assert_eq!(verifier.verify(&w), Err(SignatureError::OtherKey { version: 4, signer: other.key_id(), trusted }));
        // Claiming the trusted key's id does not help the other key.
        w.signer = trusted;
        assert_eq!(verifier.verify(&w), Err(SignatureError::Invalid { version: 4, trusted }));
    }

    #[test]
    fn keys_from_openssl_pem_files_sign_and_verify() {
        let dir = std::env::temp_dir().join(format!("rpf-weights-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (private, public) = (dir.join("weights.key"), dir.join("weights.pub"));
        let run = |args: &[&str]| {
            let out = std::process::Command::new("openssl").args(args).output().expect("openssl (scripts/setup.sh installs it)");
            assert!(out.status.success(), "openssl {args:?}: {}", String::from_utf8_lossy(&out.stderr));
        };
        run(&["genpkey", "-algorithm", "ed25519", "-out", private.to_str().unwrap()]);
        run(&["pkey", "-in", private.to_str().unwrap(), "-pubout", "-out", public.to_str().unwrap()]);
        let signer = WeightsSigner::from_pem_file(&private).unwrap();
        let verifier = WeightsVerifier::from_pem_file(&public).unwrap();
        assert_eq!(signer.key_id(), verifier.key_id());
        let mut w = weights(1);
        signer.sign(&mut w);
        assert_eq!(verifier.verify(&w), Ok(()));

        // Each key file where the other is expected, and a missing file, name the file.
        let e = WeightsSigner::from_pem_file(&public).unwrap_err().to_string();
        assert!(e.contains("weights.pub") && e.contains("BEGIN PRIVATE KEY"), "{e}");
        let e = WeightsVerifier::from_pem_file(&private).unwrap_err().to_string();
        assert!(e.contains("weights.key") && e.contains("BEGIN PUBLIC KEY"), "{e}");
        let e = WeightsVerifier::from_pem_file(&dir.join("missing.pub")).unwrap_err().to_string();
        assert!(e.contains("missing.pub"), "{e}");
        // An EC key is not an Ed25519 key.
        let ec = dir.join("ec.pub");
        run(&["genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", dir.join("ec.key").to_str().unwrap()]);
        run(&["pkey", "-in", dir.join("ec.key").to_str().unwrap(), "-pubout", "-out", ec.to_str().unwrap()]);
        let e = WeightsVerifier::from_pem_file(&ec).unwrap_err().to_string();
        assert!(e.contains("ec.pub") && e.contains("not an Ed25519 public key"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
