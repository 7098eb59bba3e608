name: a
"evil\nkey": 1
