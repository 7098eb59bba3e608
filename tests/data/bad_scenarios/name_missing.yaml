description: no name
