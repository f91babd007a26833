<?xml version="1.0"?>
<standard_name_table>
  <version_number>1</version_number>
  <last_modified>2026-01-01T00:00:00Z</last_modified>
  <institution>granxr tests</institution>
  <contact>none</contact>
</standard_name_table>
