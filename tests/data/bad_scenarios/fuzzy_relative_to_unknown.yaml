name: x
fuzzy: {relative_to: median}
