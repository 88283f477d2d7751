"""rosbag2-compatible MCAP bags, layered like ``rosbags``:

1. :mod:`~fdi_monitor.bag.schema` — message definitions (``ros2msg`` text, RIHS01 hash);
2. :mod:`~fdi_monitor.bag.codec` — the CDR codec generated from the message definitions
   stored in a bag; :mod:`~fdi_monitor.bag.cdr` — header stamps and diagnostics through it;
3. :mod:`~fdi_monitor.bag.qos`, :mod:`~fdi_monitor.bag.metadata`,
   :mod:`~fdi_monitor.bag.writer`, :mod:`~fdi_monitor.bag.reader`,
   :mod:`~fdi_monitor.bag.recover` — the bag format (MCAP file + ``metadata.yaml``);
4. :mod:`~fdi_monitor.bag.columns` — numeric fields of a topic as numpy columns, and
   messages encoded from columns (the offline tools);
5. :mod:`~fdi_monitor.bag.snapshot` — the fault-triggered snapshot ring buffer.

Problems a user can fix raise :class:`BagError` with a one-line message
(:mod:`~fdi_monitor.bag.errors`).

Nothing here imports ROS or DDS; the recorder and player nodes
(:mod:`fdi_monitor.nodes.recorder`, :mod:`fdi_monitor.nodes.player`) sit on top.
See ``docs/recorder.md``.
"""
from .columns import TopicColumns, encode_columns, read_columns, read_topic_columns
from .errors import BagError, BagExistsError, BagNotFoundError, BagTruncatedWarning
from .metadata import BAG_VERSION, load_metadata
from .qos import QosProfile, parse_qos_profiles, qos_from_runtime, qos_profiles_yaml
from .reader import BagMessage, BagReader, BagRecord, TopicInfo, read_messages, scan_mcap
from .recover import RecoveryReport, recover_bag
from .schema import MessageSchema, normalize_type_name, schema_from_class, schema_from_typestore
from .snapshot import Snapshot, SnapshotBuffer, SnapshotConfig, write_snapshot
from .writer import BagWriter, BagWriterError

__all__ = [
    "BAG_VERSION", "BagError", "BagExistsError", "BagMessage", "BagNotFoundError",
    "BagReader", "BagRecord", "BagTruncatedWarning", "BagWriter", "BagWriterError",
    "MessageSchema", "QosProfile", "RecoveryReport", "Snapshot", "SnapshotBuffer",
    "SnapshotConfig", "TopicColumns", "TopicInfo", "encode_columns", "load_metadata",
    "normalize_type_name", "parse_qos_profiles", "qos_from_runtime", "qos_profiles_yaml",
    "read_columns", "read_messages", "read_topic_columns", "recover_bag", "scan_mcap",
    "schema_from_class", "schema_from_typestore", "write_snapshot",
]
