"""Credentials of one node: its TLS certificate and key, the CA it trusts, its login.

A node's credentials directory is what ``uav certs issue NAME`` writes::

    ca.pem      the fleet CA (trust anchor: the router's certificate must chain to it)
    cert.pem    this node's certificate, CN = NAME
    key.pem     its private key (mode 600)
    login       optional, "NAME:PASSWORD" (mode 600) for zenoh's user/password auth
    sign.key    a source's command-signing secret (mode 600; see ``fabric.signing``)
    authority.toml  a vehicle's trusted sources and their secrets (mode 600)
    passwords   router only: the user/password dictionary, one "user:password" a line

``--credentials DIR`` (or env ``UAV_CREDENTIALS``) loads such a directory; the single
flags (``--tls-ca``, ``--tls-cert``, ``--tls-key``, ``--user``, ``--password-file``, env
``UAV_PASSWORD``) override its parts. :func:`zenoh_settings` turns them into zenoh 1.x
config entries: ``transport/link/tls/*`` (mutual TLS, names verified, links closed when
a certificate expires) and ``transport/auth/usrpwd/*``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from fabric.errors import ConfigError

ENV_CREDENTIALS = "UAV_CREDENTIALS"
ENV_PASSWORD = "UAV_PASSWORD"
CA_FILE, CERT_FILE, KEY_FILE = "ca.pem", "cert.pem", "key.pem"
LOGIN_FILE, PASSWORDS_FILE = "login", "passwords"
SIGN_KEY_FILE, AUTHORITY_FILE = "sign.key", "authority.toml"


@dataclass(frozen=True)
class Credentials:
    """Paths and secrets; every field optional (no credentials: a plain open fabric)."""

    ca: str | None = None
    cert: str | None = None
    key: str | None = None
    user: str | None = None
    password: str | None = None
    passwords_file: str | None = None  # router: who may log in

    @property
    def empty(self) -> bool:
        return not any((self.ca, self.cert, self.key, self.user, self.passwords_file))

    def describe(self) -> str:
        parts = [f"certificate {self.cert}" if self.cert else "",
                 f"user {self.user}" if self.user else ""]  # fmt: skip
        return ", ".join(p for p in parts if p) or "no credentials"


def _existing(directory: Path, name: str) -> str | None:
    path = directory / name
    return str(path) if path.is_file() else None


def read_login(path: Path) -> tuple[str, str]:
    """``user:password`` from a one-line file."""
    text = _read(path).strip()
    user, sep, password = text.partition(":")
    if not sep or not user or not password:
        raise ConfigError(f"{path}: expected one line 'user:password'")
    return user, password


def _read(path: Path) -> str:
    try:
        return path.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read {path}: {exc.strerror}") from None


def from_directory(directory: str) -> Credentials:
    """The credentials in a directory made by ``uav certs issue``."""
    path = Path(directory)
    if not path.is_dir():
        raise ConfigError(f"credentials directory {directory} does not exist")
    creds = Credentials(ca=_existing(path, CA_FILE), cert=_existing(path, CERT_FILE),
                        key=_existing(path, KEY_FILE),
                        passwords_file=_existing(path, PASSWORDS_FILE))  # fmt: skip
    if (path / LOGIN_FILE).is_file():
        user, password = read_login(path / LOGIN_FILE)
        creds = replace(creds, user=user, password=password)
    if not creds.ca and not creds.user and not creds.passwords_file:
        raise ConfigError(f"{directory} holds no credentials ({CA_FILE}, {LOGIN_FILE}, ...)")
    return creds


def combine(
    directory: str | None,
    *,
    ca: str | None = None,
    cert: str | None = None,
    key: str | None = None,
    user: str | None = None,
    password_file: str | None = None,
    password: str | None = None,
) -> Credentials:
    """Credentials from ``directory`` (if any) with the single values on top."""
    creds = from_directory(directory) if directory else Credentials()
    if password_file:
        password = _read(Path(password_file)).strip()
    changes = {k: v for k, v in (("ca", ca), ("cert", cert), ("key", key), ("user", user),
                                 ("password", password)) if v}  # fmt: skip
    creds = replace(creds, **changes)
    if bool(creds.cert) != bool(creds.key):
        raise ConfigError("a TLS certificate needs its key (--tls-cert with --tls-key)")
    if (creds.cert or creds.key) and not creds.ca:
        raise ConfigError("a TLS certificate needs the CA to trust (--tls-ca ca.pem)")
    if bool(creds.user) != bool(creds.password):
        raise ConfigError("user/password login needs both --user and a password")
    for path in (creds.ca, creds.cert, creds.key, creds.passwords_file):
        if path and not Path(path).is_file():
            raise ConfigError(f"credentials file {path} does not exist")
    return creds


def zenoh_settings(creds: Credentials) -> dict[str, object]:
    """zenoh config path -> value for ``creds`` (empty for no credentials)."""
    out: dict[str, object] = {}
    if creds.ca:
        tls = "transport/link/tls/"
        out[tls + "root_ca_certificate"] = creds.ca
        out[tls + "verify_name_on_connect"] = True
        out[tls + "close_link_on_expiration"] = True
        if creds.cert and creds.key:
            out[tls + "enable_mtls"] = True
            for side in ("listen", "connect"):  # a peer both accepts and opens links
                out[f"{tls}{side}_certificate"] = creds.cert
                out[f"{tls}{side}_private_key"] = creds.key
    if creds.user and creds.password:
        out["transport/auth/usrpwd/user"] = creds.user
        out["transport/auth/usrpwd/password"] = creds.password
    if creds.passwords_file:
        out["transport/auth/usrpwd/dictionary_file"] = creds.passwords_file
    return out
