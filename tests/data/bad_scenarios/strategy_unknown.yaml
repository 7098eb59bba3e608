name: x
strategy: fuzzy
