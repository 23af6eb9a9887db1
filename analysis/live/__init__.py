"""The live study (generated here, not archived): corruption pages, live records, results and figures."""
