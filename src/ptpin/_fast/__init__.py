"""Sources and layouts of the compiled kernel (:mod:`ptpin.fast`)."""
