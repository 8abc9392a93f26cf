"""The viseme database: HDF5 schema, reading, writing, validation, and the small
shared vocabulary every other package uses (errors, progress, atomic output,
marker layouts, the Mandarin phone inventory).

Depends on nothing of ours.
"""
