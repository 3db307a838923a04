"""The crane's PLC over OPC UA: the mapping file, the bridge (a driving view) and a PLC simulator (asyncua)."""
