"""rosbag2-compatible MCAP bags, layered like ``rosbags``:

1. :mod:`~fdi_monitor.bag.schema` — message definitions (``ros2msg`` text, RIHS01 hash);
2. :mod:`~fdi_monitor.bag.cdr` — CDR bytes (small decoders for headers and diagnostics);
3. :mod:`~fdi_monitor.bag.qos`, :mod:`~fdi_monitor.bag.metadata`,
   :mod:`~fdi_monitor.bag.writer`, :mod:`~fdi_monitor.bag.reader`,
   :mod:`~fdi_monitor.bag.recover` — the bag format (MCAP file + ``metadata.yaml``);
4. :mod:`~fdi_monitor.bag.snapshot` — the fault-triggered snapshot ring buffer.

Nothing here imports ROS or DDS; the recorder and player nodes
(:mod:`fdi_monitor.nodes.recorder`, :mod:`fdi_monitor.nodes.player`) sit on top.
See ``docs/recorder.md``.
"""
from .metadata import BAG_VERSION, load_metadata
from .qos import QosProfile, parse_qos_profiles, qos_from_runtime, qos_profiles_yaml
from .reader import BagMessage, BagReader, BagRecord, TopicInfo, read_messages, scan_mcap
from .recover import RecoveryReport, recover_bag
from .schema import MessageSchema, normalize_type_name, schema_from_class, schema_from_typestore
from .snapshot import Snapshot, SnapshotBuffer, SnapshotConfig, write_snapshot
from .writer import BagWriter, BagWriterError

__all__ = [
    "BAG_VERSION", "BagMessage", "BagReader", "BagRecord", "BagWriter", "BagWriterError",
    "MessageSchema", "QosProfile", "RecoveryReport", "Snapshot", "SnapshotBuffer",
    "SnapshotConfig", "TopicInfo", "load_metadata", "normalize_type_name",
    "parse_qos_profiles", "qos_from_runtime", "qos_profiles_yaml", "read_messages", "recover_bag", "scan_mcap",
    "schema_from_class", "schema_from_typestore", "write_snapshot",
]
