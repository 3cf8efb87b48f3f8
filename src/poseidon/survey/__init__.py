"""What a dive gives its scientist (paper section 5): the geolocated table, regions, maps."""
