"""The app layer (ARCHITECTURE.md): the ``takead`` command (:mod:`takead.app.cli`), the paper's
experiments (:mod:`takead.app.experiments`), the results report (:mod:`takead.app.report`) and the
paper's own bookkeeping (:mod:`takead.app.paper`: its post-optimisation settings, Table IV's
variants). It imports everything below it; nothing below imports it (``tests/test_layers.py``
reads the layer from the directory)."""
