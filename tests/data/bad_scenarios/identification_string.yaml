name: x
identification: "abc"
