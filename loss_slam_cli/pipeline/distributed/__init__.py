"""Work spread over Ray (an optional extra): a local instance sized to the machine, or an existing cluster.

session.py  ray_session(address): connect or start, and the one-line error when Ray is not installed
units.py    independent units (a sweep's cells, a batch's recordings) as Ray tasks, or in this process;
            retried once, failures reported by name, the other units kept
extract.py  extraction on actors that load the encoder once, frames in chunks, files written by the driver
"""
