name: x
description: [1, 2]
