name: a
observer: {enabled: on}
