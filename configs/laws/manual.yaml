# Laws written by hand (for the w/ Manual Laws, + Manual Laws and Manual Laws Inf. ablations).
laws:
  - name: Plan Before Acting
    description: Look at what is still missing and what you hold before choosing; explore a room before searching it for objects.
    provenance: []
  - name: Fill Both Hands
    description: Carry two things, or a container with up to three targets and one more in the other hand, before going to the bed.
    provenance: []
  - name: Share What You Find
    description: Tell your partner which targets you saw and which you take, so that nobody walks for the same object.
    provenance: []
