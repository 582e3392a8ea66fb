"""The closed swarm: who each process is, and what it may say and hear (Zenoh 1.x).

The world is the router. Every module and the observer proves who it is to it: with
a user name and password (``transport/auth/usrpwd``) on one machine, or with a
certificate signed by the swarm's own authority (mutual TLS) across machines. The
world's credentials make it the router that checks them, and it enforces an access
list that denies by default (``access_control``): module i may publish only what
module i sends and subscribe only to what it receives; the world only the world's
keys; the observer may subscribe to everything and query the settings, and publish
nothing. Everyone talks through the router (client mode), so no direct link goes
around the list. The world's own session is the router: its messages pass no
check, and it publishes only the world's keys.

A process's credentials are a Zenoh config file (JSON) holding just those keys, and
``metadata.swarm_role`` naming whose they are; the observer's is a whole config for
zenoh-cli. The files are readable by their owner only.
"""
from __future__ import annotations

import datetime
import ipaddress
import json
import os
import secrets
import stat
from dataclasses import dataclass
from pathlib import Path

from . import kinds
from .signing import new_key

DECLARATIONS = ["declare_subscriber", "declare_queryable", "liveliness_token",
                "declare_liveliness_subscriber", "liveliness_query"]


class SecurityError(ValueError):
    """Credentials that cannot be used; the message names the file and why."""


def role_of_module(i: int) -> str:
    return f"module-{i}"


Grant = tuple[list, list]  # (message types, key expressions)


def grants(name: str, n: int) -> dict[str, tuple[list[Grant], list[Grant]]]:
    """What each role may do on its own link to a router: (ingress, egress) grants, for
    the world, each module and the observer.

    Zenoh matches a rule's key expression by inclusion: the rule's must include the
    message's. A subscriber's router needs egress rules too (put to the subscriber,
    query to the queryable, reply to the querier), and every session needs the
    egress of declarations, which tell a declared publisher who listens.
    """
    S = f"swarm/{name}"
    # what each may publish, and what is delivered to it, from the table of kinds
    world_sends = kinds.sent_by_world()
    module_sends = kinds.sent_by_modules()

    def key(k, dst="*", src="*"):
        return f"{S}/" + k.key.replace("<dst>", str(dst)).replace("<src>", str(src))

    to_modules = [k for k in kinds.TABLE.values() if k.to_modules]
    out = {"world": (
        [(["put", "delete"], [key(k) for k in world_sends]),
         (["declare_subscriber"], [f"{S}/world/**"]),
         (["declare_queryable", "reply"], [f"{S}/config"]),
         (["liveliness_token"], [f"{S}/alive/world"]),
         (["declare_liveliness_subscriber", "liveliness_query"], [f"{S}/alive/**"])],
        [(["put", "delete"], [key(k) for k in module_sends if k.to_world]),
         (["query"], [f"{S}/config"]),
         (DECLARATIONS, [f"{S}/**"])])}
    for i in range(n):
        out[role_of_module(i)] = (
            [(["put", "delete"], [key(k, src=i) for k in module_sends]),
             (["declare_subscriber"], [f"{S}/module/{i}/**"]),
             (["query"], [f"{S}/config"]),
             (["liveliness_token"], [f"{S}/alive/module/{i}"]),
             (["declare_liveliness_subscriber", "liveliness_query"], [f"{S}/alive/**"])],
            # a broadcast's key is the literal module/*/...: module/<i>/** does not include it
            [(["put", "delete"], [key(k, dst=i) for k in to_modules]),
             (["reply"], [f"{S}/config"]),
             (DECLARATIONS, [f"{S}/**"])])
    out["observer"] = (
        [(["declare_subscriber"], [f"{S}/**"]),
         (["query"], [f"{S}/config"]),
         (["declare_liveliness_subscriber", "liveliness_query"], [f"{S}/alive/**"])],
        [(["put", "delete"], [f"{S}/**"]),
         (["reply"], [f"{S}/config"]),
         (DECLARATIONS, [f"{S}/**"])])
    return out


def union(grant_lists) -> list[Grant]:
    """The grants of several roles as one role's: each message type set, with every key
    expression any of them has for it."""
    merged: dict[tuple, dict] = {}
    for grant_list in grant_lists:
        for messages, keys in grant_list:
            merged.setdefault(tuple(messages), {}).update(dict.fromkeys(keys))
    return [(list(m), list(keys)) for m, keys in merged.items()]


def compile_list(roles: dict[str, tuple[dict, list[Grant], list[Grant]]]) -> dict:
    """A router's ``access_control``: for each role, its subject (how the router knows its
    link: ``{"usernames": [...]}`` or ``{"cert_common_names": [...]}``) and its
    (ingress, egress) grants. It denies what no grant allows."""
    rules, subjects, policies = [], [], []
    for who, (subject, ingress, egress) in roles.items():
        ids = []
        for flow, grant_list in (("ingress", ingress), ("egress", egress)):
            for k, (messages, keys) in enumerate(grant_list):
                rid = f"{who}-{flow}-{k}"
                rules.append({"id": rid, "permission": "allow", "flows": [flow],
                              "messages": messages, "key_exprs": keys})
                ids.append(rid)
        subjects.append({"id": who, **subject})
        policies.append({"id": f"{who}-policy", "rules": ids, "subjects": [who]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def access_list(name: str, n: int, subject_key: str = "usernames") -> dict:
    """The router's ``access_control`` for swarm ``name`` of ``n`` modules, each process
    on a link of its own: ``subject_key`` is ``usernames`` (passwords) or
    ``cert_common_names`` (mutual TLS)."""
    return compile_list({who: ({subject_key: [who]}, *g) for who, g in grants(name, n).items()})


# --- a router per host --------------------------------------------------------------------

def role_of_router(k: int) -> str:
    return f"router-{k}"


def host_of(i: int, n: int, k: int) -> int:
    """The host of module i of n on k hosts: as even a split as the ids allow, in order."""
    return i * k // n


def hosts_access_lists(name: str, n: int, k: int, module_key: str = "usernames",
                       link_key: str = "cert_common_names") -> tuple[dict, list[dict]]:
    """The access lists of a swarm on ``k`` hosts: the world's router's, and each host's
    router's.

    A Zenoh router knows a message only by the link it came on: one that a host router
    forwards carries no identity of the module that sent it. So each module's rules
    are enforced where its own link is, at its host's router (``module_key``: how that
    router knows it); that router's link to the world's router (known by the world's
    certificate, ``link_key``) may carry only what its modules may send and receive.
    The world's router grants each host router's link (its certificate) just the same:
    the union of its modules' rules. The observer joins the world's router."""
    g = grants(name, n)
    mods = [[i for i in range(n) if host_of(i, n, k) == h] for h in range(k)]
    world: dict = {}
    routers = []
    for h in range(k):
        ingress = union(g[role_of_module(i)][0] for i in mods[h])
        egress = union(g[role_of_module(i)][1] for i in mods[h])
        world[role_of_router(h)] = ({link_key: [role_of_router(h)]}, ingress, egress)
        own = {role_of_module(i): ({module_key: [role_of_module(i)]}, *g[role_of_module(i)])
               for i in mods[h]}
        own["world"] = ({link_key: ["world"]}, egress, ingress)  # the other way round
        routers.append(compile_list(own))
    world["observer"] = ({link_key: ["observer"]}, *g["observer"])
    return compile_list(world), routers


def _private_dir(d: Path) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    os.chmod(d, stat.S_IRWXU)
    return d


def _write_private(path: Path, text: str) -> Path:
    """Readable by its owner only, and whole as soon as it exists (a rename)."""
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, stat.S_IRUSR | stat.S_IWUSR)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(tmp, stat.S_IRUSR | stat.S_IWUSR)
    os.replace(tmp, path)
    return path


def _config_file(path: Path, role: str, keys: dict, signing: dict | None = None) -> Path:
    meta = {"swarm_role": role, **((signing or {}).get(role) or {})}
    return _write_private(path, json.dumps({**keys, "metadata": meta}, indent=2) + "\n")


def _signing_keys(n: int) -> dict:
    """Per run, an Ed25519 key pair for each module: module i's credentials hold its
    private key, the world's every public key (it hands them out in its config)."""
    pairs = [new_key() for _ in range(n)]
    out = {role_of_module(i): {"signing_key": priv.hex()} for i, (priv, _) in enumerate(pairs)}
    out["world"] = {"verify_keys": [pub.hex() for _, pub in pairs]}
    return out


def observer_config(endpoint: str, auth: dict) -> dict:
    """A whole Zenoh config for zenoh-cli: a client of ``endpoint``, who it is."""
    return {"mode": "client", "connect": {"endpoints": [endpoint]},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            **auth}


def observer_command(path: Path, name: str) -> str:
    return (f"zenoh --mode client --config {path} subscribe -k 'swarm/{name}/**' "
            f"--decoder swarm")


# --- passwords, for a swarm on one machine ----------------------------------------------

def make_passwords(folder: str | Path, name: str, n: int, endpoint: str) -> dict:
    """A user and password for each module and the observer, in ``folder``: one
    credentials file each, and the world's, which makes it the router that checks them:
    the users' table and the access list. Returns the world's keys."""
    d = _private_dir(Path(folder))
    users, signing = {}, _signing_keys(n)
    for role in [*(role_of_module(i) for i in range(n)), "observer"]:
        users[role] = secrets.token_urlsafe(18)
        auth = {"transport": {"auth": {"usrpwd": {"user": role, "password": users[role]}}}}
        if role == "observer":
            _config_file(d / "observer.json5", role, observer_config(endpoint, auth))
        else:
            _config_file(d / f"{role}.json", role, auth, signing)
    table = _write_private(d / "users.txt", "".join(f"{u}:{p}\n" for u, p in users.items()))
    router = {"transport": {"auth": {"usrpwd": {"dictionary_file": str(table)}}},
              "access_control": access_list(name, n)}
    _config_file(d / "world.json", "world", router, signing)
    return router


# --- certificates, for a swarm across machines ------------------------------------------

def _key():
    from cryptography.hazmat.primitives.asymmetric import ec
    return ec.generate_private_key(ec.SECP256R1())


def _pem(key=None, cert=None) -> str:
    from cryptography.hazmat.primitives import serialization
    if key is not None:
        return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                 serialization.NoEncryption()).decode()
    return cert.public_bytes(serialization.Encoding.PEM).decode()


def _certificate(cn: str, key, issuer, issuer_key, sans=(), ca=False, days=365):
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
    now = datetime.datetime.now(datetime.timezone.utc)
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])
    b = (x509.CertificateBuilder().subject_name(subject)
         .issuer_name(subject if issuer is None else issuer.subject)
         .public_key(key.public_key()).serial_number(x509.random_serial_number())
         .not_valid_before(now - datetime.timedelta(minutes=5))
         .not_valid_after(now + datetime.timedelta(days=days))
         .add_extension(x509.BasicConstraints(ca=ca, path_length=0 if ca else None),
                        critical=True))
    if ca:
        b = b.add_extension(x509.KeyUsage(
            digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
            key_encipherment=False, data_encipherment=False, key_agreement=False,
            encipher_only=False, decipher_only=False), critical=True)
    else:
        names = []
        for h in sans:
            try:
                names.append(x509.IPAddress(ipaddress.ip_address(h)))
            except ValueError:
                names.append(x509.DNSName(h))
        b = (b.add_extension(x509.SubjectAlternativeName(names), critical=False)
             .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                   ExtendedKeyUsageOID.CLIENT_AUTH]),
                            critical=False))
    return b.sign(issuer_key, hashes.SHA256())


class _Authority:
    """The swarm's own certificate authority in folder ``d`` (``ca.pem``; ``ca.key`` too if
    ``keep_key``), issuing each process a certificate whose common name is its role."""

    def __init__(self, d: Path, name: str, keep_key: bool = True):
        self.d, self.key = d, _key()
        self.cert = _certificate(f"swarm-{name}-ca", self.key, None, self.key, ca=True)
        _write_private(d / "ca.pem", _pem(cert=self.cert))
        if keep_key:
            _write_private(d / "ca.key", _pem(key=self.key))

    def tls(self, role: str, sans=(), listen: bool = False, connect: bool = False) -> dict:
        """``role``'s certificate and key, written; the Zenoh TLS keys that use them to
        listen (checking every client's certificate) and to connect (checking the
        listener's name)."""
        k = _key()
        cert = _certificate(role, k, self.cert, self.key, sans=[role, *sans])
        pem, key = _write_private(self.d / f"{role}.pem", _pem(cert=cert)), \
            _write_private(self.d / f"{role}.key", _pem(key=k))
        tls = {"root_ca_certificate": str(self.d / "ca.pem"), "enable_mtls": True}
        if listen:
            tls.update(listen_private_key=str(key), listen_certificate=str(pem))
        if connect:
            tls.update(connect_private_key=str(key), connect_certificate=str(pem),
                       verify_name_on_connect=True)
        return tls


def make_keys(folder: str | Path, name: str, n: int, hosts=("127.0.0.1", "localhost"),
              connect: str = "tls/127.0.0.1:7447") -> Path:
    """A certificate authority and a certificate (CN = the role) for the world, each
    module and the observer, with each process's credentials file: the world's makes it
    the router, enforcing the access list by certificate name; ``hosts`` are the names
    and addresses the world's certificate is valid for; ``connect`` goes into the
    observer's zenoh-cli config."""
    d = _private_dir(Path(folder))
    signing = _signing_keys(n)
    ca = _Authority(d, name)
    for role in ["world", *(role_of_module(i) for i in range(n)), "observer"]:
        if role == "world":  # the router: the listening side, and the access list
            keys = {"transport": {"link": {"tls": ca.tls(role, hosts, listen=True)}},
                    "access_control": access_list(name, n, "cert_common_names")}
        else:
            keys = {"transport": {"link": {"tls": ca.tls(role, hosts, connect=True)}}}
        if role == "observer":
            _config_file(d / "observer.json5", role, observer_config(connect, keys))
        else:
            _config_file(d / f"{role}.json", role, keys, signing)
    return d


def make_hosts(folder: str | Path, name: str, n: int, k: int, world_hosts, connect: str,
               passwords: bool) -> Path:
    """The credentials of a swarm on ``k`` hosts, a router on each, its modules its
    clients (``host_of``), and the host routers clients of the world's router.

    The links between routers are mutual TLS: the world's router knows each host
    router by its certificate (CN ``router-<k>``), and each host router knows the
    world's by its (CN ``world``, valid for ``world_hosts``). The modules prove who they
    are to their host's router with certificates (across machines, ``swarm keys
    --routers K``; a router's certificate is valid for 127.0.0.1 and localhost: its
    modules are on its host) or with ``passwords`` (``swarm run --hosts K``: a user and
    password each, and each router's table of its modules' users). The observer joins
    the world's router at ``connect`` with its certificate. ``hosts_access_lists``
    says what each link may carry."""
    d = _private_dir(Path(folder))
    meta = _signing_keys(n)
    ca = _Authority(d, name, keep_key=not passwords)
    world_acl, router_acls = hosts_access_lists(
        name, n, k, "usernames" if passwords else "cert_common_names")
    _config_file(d / "world.json", "world", {
        "transport": {"link": {"tls": ca.tls("world", world_hosts, listen=True)}},
        "access_control": world_acl}, meta)
    local = ("127.0.0.1", "localhost")
    for h in range(k):
        role, mods = role_of_router(h), [i for i in range(n) if host_of(i, n, k) == h]
        transport: dict = {"link": {"tls": ca.tls(role, local, listen=not passwords,
                                                  connect=True)}}
        if passwords:
            users = {role_of_module(i): secrets.token_urlsafe(18) for i in mods}
            for user, password in users.items():
                _config_file(d / f"{user}.json", user, {"transport": {"auth": {"usrpwd": {
                    "user": user, "password": password}}}}, meta)
            table = _write_private(d / f"users-{role}.txt",
                                   "".join(f"{u}:{p}\n" for u, p in users.items()))
            transport["auth"] = {"usrpwd": {"dictionary_file": str(table)}}
        else:
            for i in mods:
                _config_file(d / f"{role_of_module(i)}.json", role_of_module(i), {
                    "transport": {"link": {"tls": ca.tls(role_of_module(i), connect=True)}}},
                    meta)
        meta[role] = {"modules": mods}
        _config_file(d / f"{role}.json", role, {"transport": transport,
                                                "access_control": router_acls[h]}, meta)
    observer = {"transport": {"link": {"tls": ca.tls("observer", connect=True)}}}
    _config_file(d / "observer.json5", "observer", observer_config(connect, observer))
    return d


# --- reading a process's credentials ------------------------------------------------------

@dataclass(frozen=True)
class Credentials:
    """A process's credentials file, read once: its Zenoh keys (authentication, TLS, a
    router's access list) and what it holds for signed records and a host's router."""
    zenoh: dict
    role: str
    signing_key: bytes | None = None  # a module's, to sign its flood records
    verify_keys: tuple[bytes, ...] = ()  # the world's: every module's public key
    modules: tuple[int, ...] = ()  # a host router's: the ids of its modules


def read(path: str | Path, role: str | None = None) -> Credentials:
    """A credentials file; with ``role``, refuse the file of another process."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except OSError as e:
        raise SecurityError(f"cannot read credentials {p}: {e.strerror}") from None
    except ValueError as e:
        raise SecurityError(f"credentials {p} are not JSON: {e}") from None
    meta = data.pop("metadata", {}) if isinstance(data, dict) else {}
    have = meta.get("swarm_role") if isinstance(meta, dict) else None
    if not isinstance(data, dict) or not have:
        raise SecurityError(f"{p} holds no swarm credentials (no metadata.swarm_role)")
    if role is not None and have != role:
        raise SecurityError(f"{p} holds the credentials of {have.replace('-', ' ')}, not of "
                            f"{role.replace('-', ' ')}")
    try:
        key = bytes.fromhex(meta["signing_key"]) if "signing_key" in meta else None
        verify = tuple(bytes.fromhex(k) for k in meta.get("verify_keys", []))
    except (TypeError, ValueError):
        raise SecurityError(f"{p}: its signing keys are not hex") from None
    return Credentials(data, have, key, verify, tuple(int(i) for i in meta.get("modules", [])))


def load(path: str | Path, role: str | None = None) -> dict:
    """A credentials file's Zenoh keys (without its metadata)."""
    return read(path, role).zenoh


if __name__ == "__main__":  # python -m agreeswarm.bus.security NAME N: the router's access list
    import sys
    print(json.dumps(access_list(sys.argv[1], int(sys.argv[2])), indent=2))
