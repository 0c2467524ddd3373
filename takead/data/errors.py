"""The error of data that does not match what it claims to be (its own module: the codecs below
:mod:`takead.data.schema` raise it too)."""

from takead.errors import InputError


class DataError(InputError):
    """A sample, schema or file that does not match what it claims to be."""
