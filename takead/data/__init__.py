"""Typed per-step sample records and their MCAP storage (see :mod:`takead.data.schema`)."""

from takead.data.mcap_check import CheckResult, check_file, cut_samples, inspect, inspect_file
from takead.data.mcap_io import SAMPLE_TOPIC, SCALARS_TOPIC, SCENE_TOPIC, SampleWriter, readable, recovered_copy
from takead.data.mcap_read import SampleBatch, count_samples, file_metadata, mcap_files, read_dir, read_samples
from takead.data.schema import (
    BIN_COLUMNS,
    FORMAT_VERSION,
    MESSAGE_ENCODING,
    META_KEYS,
    META_TYPES,
    OBS_KEYS,
    SCHEMA_ENCODING,
    SCHEMA_NAME,
    VERSION,
    DataError,
    FieldSpec,
    SampleSchema,
    sample_schema,
)

__all__ = [
    "BIN_COLUMNS", "FORMAT_VERSION", "MESSAGE_ENCODING", "META_KEYS", "META_TYPES", "OBS_KEYS", "SAMPLE_TOPIC",
    "SCALARS_TOPIC", "SCENE_TOPIC", "SCHEMA_ENCODING", "SCHEMA_NAME", "VERSION", "CheckResult", "DataError", "FieldSpec",
    "SampleBatch", "SampleSchema", "SampleWriter", "check_file", "count_samples", "cut_samples", "file_metadata", "inspect",
    "inspect_file", "mcap_files", "read_dir", "read_samples", "readable", "recovered_copy", "sample_schema",
]
