"""The fault-injection suite: nodes killed, garbage streams, bursts, bad parameters, a second
client, the DAQ link cut; each test checks the graph's invariants under its faults."""
