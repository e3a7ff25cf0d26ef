"""Fault injection between the bus and the nodes: proxy, arbitration, injectors, the campaign."""
