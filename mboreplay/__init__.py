"""mboreplay: offline log analysis and momentum-observer replay for legged robots."""

__version__ = "0.1.0"
