"""QoS profiles by name, backend-neutral, mapped to DDS policies as rmw_cyclonedds does.

Node code passes these profiles (or an int depth, as rclpy allows) to
``create_publisher`` / ``create_subscription``.  The rclpy backend converts them to
``rclpy.qos.QoSProfile``; the DDS backend maps them with :func:`to_dds_qos`, following
``create_readwrite_qos`` of rmw_cyclonedds_cpp (Jazzy):

=================  =====================================================================
ROS policy          DDS policy set
=================  =====================================================================
keep_last N         History KEEP_LAST(N)
keep_all            History KEEP_ALL
reliable            Reliability RELIABLE, max_blocking_time = infinity
best_effort         Reliability BEST_EFFORT
volatile            Durability VOLATILE
transient_local     Durability TRANSIENT_LOCAL + DurabilityService(0 s, same history)
deadline / lifespan Deadline / Lifespan when given (unspecified → DDS default, infinite)
liveliness          Liveliness AUTOMATIC, lease = given or infinite
(always)            WriterDataLifecycle(autodispose=False), DataRepresentation XCDR1,
                    USER_DATA ``typehash=RIHS01_<hex>;``
=================  =====================================================================

Named profiles (rmw ``rmw_qos_profile_*``): :data:`DEFAULT` (reliable, keep-last 10,
volatile), :data:`SENSOR_DATA` (best effort, keep-last 5, volatile), :data:`RELIABLE_KEEP_ALL`
(reliable, keep-all, volatile; observer and recorder inputs), :data:`SYSTEM_DEFAULT`
(keep-last 1, reliable, volatile: what rmw_cyclonedds turns "system default" into),
:data:`PARAMETERS` (reliable, keep-last 1000), :data:`SERVICES_DEFAULT` (reliable,
keep-last 10) and :data:`TRANSIENT_LOCAL` (reliable, keep-last 1, transient local: "latched").
"""
from __future__ import annotations

from dataclasses import dataclass, replace

__all__ = ["QoSProfile", "DEFAULT", "SENSOR_DATA", "RELIABLE_KEEP_ALL", "SYSTEM_DEFAULT",
           "PARAMETERS", "SERVICES_DEFAULT", "TRANSIENT_LOCAL", "PROFILES", "profile",
           "as_profile", "to_dds_qos", "compatible"]

_RELIABILITY = ("reliable", "best_effort")
_DURABILITY = ("volatile", "transient_local")
_HISTORY = ("keep_last", "keep_all", "unknown")


@dataclass(frozen=True)
class QoSProfile:
    """A ROS 2 QoS profile (the subset the package uses).

    Parameters
    ----------
    reliability : {"reliable", "best_effort"}
    durability : {"volatile", "transient_local"}
    history : {"keep_last", "keep_all", "unknown"}
        ``"unknown"`` only describes a discovered endpoint whose vendor does not announce
        its history (rmw's ``RMW_QOS_POLICY_HISTORY_UNKNOWN``); it cannot create one.
    depth : int
        History depth for ``keep_last`` (>= 1); ignored (0 by convention) otherwise.
    deadline, lifespan, liveliness_lease : float or None
        Seconds; None means unspecified (DDS default: infinite).
    """

    reliability: str = "reliable"
    durability: str = "volatile"
    history: str = "keep_last"
    depth: int = 10
    deadline: float | None = None
    lifespan: float | None = None
    liveliness_lease: float | None = None

    def __post_init__(self):
        if self.reliability not in _RELIABILITY:
            raise ValueError(f"QoSProfile reliability={self.reliability!r}: expected one of {_RELIABILITY}")
        if self.durability not in _DURABILITY:
            raise ValueError(f"QoSProfile durability={self.durability!r}: expected one of {_DURABILITY}")
        if self.history not in _HISTORY:
            raise ValueError(f"QoSProfile history={self.history!r}: expected one of {_HISTORY}")
        if isinstance(self.depth, bool) or not isinstance(self.depth, int) or \
                (self.history == "keep_last" and not 1 <= self.depth <= 2**31 - 1):
            raise ValueError(f"QoSProfile depth={self.depth!r}: expected an int in [1, 2^31-1] "
                             "for keep_last")
        for name in ("deadline", "lifespan", "liveliness_lease"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"QoSProfile {name}={value!r}: expected seconds > 0 or None")

    def with_(self, **changes) -> "QoSProfile":
        """Copy with some policies changed (``DEFAULT.with_(depth=100)``)."""
        return replace(self, **changes)


DEFAULT = QoSProfile()
SENSOR_DATA = QoSProfile(reliability="best_effort", depth=5)
RELIABLE_KEEP_ALL = QoSProfile(history="keep_all", depth=0)
SYSTEM_DEFAULT = QoSProfile(depth=1)
PARAMETERS = QoSProfile(depth=1000)
SERVICES_DEFAULT = QoSProfile(depth=10)
TRANSIENT_LOCAL = QoSProfile(durability="transient_local", depth=1)

PROFILES = {
    "default": DEFAULT, "sensor_data": SENSOR_DATA, "reliable_keep_all": RELIABLE_KEEP_ALL,
    "system_default": SYSTEM_DEFAULT, "parameters": PARAMETERS,
    "services_default": SERVICES_DEFAULT, "transient_local": TRANSIENT_LOCAL,
}


def profile(name: str) -> QoSProfile:
    """Named profile (case-insensitive; ``"sensor_data"``, ``"default"``, ...)."""
    try:
        return PROFILES[str(name).lower()]
    except KeyError:
        raise ValueError(f"unknown QoS profile {name!r}; expected one of {sorted(PROFILES)}") from None


def as_profile(qos) -> QoSProfile:
    """Normalise what node code may pass as ``qos``: a profile, a profile name or an int depth.

    An int ``N`` means keep-last N, reliable, volatile, as in rclpy.
    """
    if isinstance(qos, QoSProfile):
        return qos
    if isinstance(qos, bool):
        raise TypeError(f"qos={qos!r}: expected a QoSProfile, a profile name or an int depth")
    if isinstance(qos, int):
        return QoSProfile(depth=qos)
    if isinstance(qos, str):
        return profile(qos)
    raise TypeError(f"qos={qos!r}: expected a QoSProfile, a profile name or an int depth")


def compatible(offered: QoSProfile, requested: QoSProfile) -> bool:
    """DDS request/offer rule for the policies modelled here (writer ``offered``, reader ``requested``).

    A best-effort writer does not match a reliable reader; a volatile writer does not match a
    transient-local reader; a writer deadline must be no longer than the reader's.
    """
    if offered.reliability == "best_effort" and requested.reliability == "reliable":
        return False
    if offered.durability == "volatile" and requested.durability == "transient_local":
        return False
    if requested.deadline is not None and (offered.deadline is None or offered.deadline > requested.deadline):
        return False
    return True


def _ns(seconds: float) -> int:
    return int(round(seconds * 1e9))


def to_dds_qos(qos: QoSProfile, type_hash: str | None = None):
    """cyclonedds ``Qos`` for a reader or writer, as rmw_cyclonedds ``create_readwrite_qos``.

    Parameters
    ----------
    qos : QoSProfile
    type_hash : str or None
        ``RIHS01_<hex>``; put in USER_DATA as ``typehash=<hash>;`` (REP 2011 discovery).
    """
    from cyclonedds.core import Policy, Qos
    from cyclonedds.util import duration

    infinite = duration(infinite=True)
    qos = as_profile(qos)
    if qos.history == "unknown":
        raise ValueError("to_dds_qos: history='unknown' describes a discovered endpoint; "
                         "a reader or writer needs keep_last or keep_all")
    history = Policy.History.KeepAll if qos.history == "keep_all" else Policy.History.KeepLast(qos.depth)
    policies = [
        Policy.WriterDataLifecycle(autodispose=False),
        history,
        Policy.Reliability.Reliable(max_blocking_time=infinite) if qos.reliability == "reliable"
        else Policy.Reliability.BestEffort,
    ]
    if qos.durability == "transient_local":
        policies += [Policy.Durability.TransientLocal,
                     Policy.DurabilityService(cleanup_delay=0, history=history, max_samples=-1,
                                              max_instances=-1, max_samples_per_instance=-1)]
    else:
        policies.append(Policy.Durability.Volatile)
    if qos.lifespan is not None:
        policies.append(Policy.Lifespan(_ns(qos.lifespan)))
    if qos.deadline is not None:
        policies.append(Policy.Deadline(_ns(qos.deadline)))
    lease = infinite if qos.liveliness_lease is None else _ns(qos.liveliness_lease)
    policies.append(Policy.Liveliness.Automatic(lease_duration=lease))
    # XCDR1 only: ROS 2 readers/writers (rmw_cyclonedds) use classic CDR; an XCDR2 writer
    # would not match them.
    policies.append(Policy.DataRepresentation(use_cdrv0_representation=True))
    if type_hash:
        policies.append(Policy.Userdata(data=f"typehash={type_hash};".encode("ascii")))
    return Qos(*policies)
