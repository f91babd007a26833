"""File formats: parsing and indexing LIGGGHTS output, writing exports. No physics here."""
