laws:
- name: Check Before Acting
  description: Only choose actions that can start now.
  provenance:
  - tw1-f00-p6963887-l6042371-rare-food
  - tw1-f01-p6562642-l3191162-rare-stuff
  - tw1-f02-p4820523-l9160246-enough-food
  - tw1-f05-p2389969-l685840-enough-food
  - tw1-f07-p8765798-l3377998-rare-food
  - tw1-f08-p5105471-l8384355-rare-food
  - tw1-f16-p7741549-l1616940-rare-stuff
  - tw1-f16-p9342739-l2167767-enough-food
  - tw1-f17-p0154830-l2435563-rare-stuff
  - tw1-f18-p3172054-l9258249-rare-stuff
  - tw1-f23-p4360754-l8758310-enough-stuff
  - tw1-f23-p8546929-l2639251-enough-food
  - tw1-f26-p3104465-l8991267-enough-food
  - tw1-f26-p9432426-l7274445-rare-food
  - tw1-f27-p1989022-l7740497-enough-stuff
  - tw1-f28-p8019739-l3131072-enough-food
  - tw1-f31-p9269071-l7794658-rare-food
  - tw1-f37-p1629657-l9081164-rare-food
  evidence:
    failed: 18
    successful: 3
    failed_episodes: 83
    successful_episodes: 45
    lift: 2.6265
- name: Prioritize Containers
  description: 'Fetch a container early: one trip then carries four targets.'
  provenance:
  - tw1-f00-p1256739-l8972788-enough-food
  - tw1-f00-p4625778-l6694329-enough-stuff
  - tw1-f00-p9059490-l6222157-enough-stuff
  - tw1-f01-p5914516-l8072556-rare-stuff
  - tw1-f02-p4820523-l9160246-enough-food
  - tw1-f03-p2302246-l1500239-enough-food
  - tw1-f03-p2439277-l2155411-rare-food
  - tw1-f05-p0057050-l8203428-rare-food
  - tw1-f07-p0652838-l5545100-enough-food
  - tw1-f07-p2925221-l8528423-enough-stuff
  - tw1-f07-p6474279-l997581-rare-food
  - tw1-f07-p6828136-l7254497-rare-stuff
  - tw1-f08-p2229308-l9017989-rare-food
  - tw1-f08-p5105471-l8384355-rare-food
  - tw1-f08-p8675905-l912534-rare-stuff
  - tw1-f10-p0509461-l2761322-enough-stuff
  - tw1-f11-p0234341-l3779363-enough-stuff
  - tw1-f12-p4255480-l8873078-enough-stuff
  - tw1-f15-p2234904-l9706100-enough-stuff
  - tw1-f15-p9315979-l2398223-enough-stuff
  - tw1-f17-p6349697-l3349273-rare-stuff
  - tw1-f18-p3172054-l9258249-rare-stuff
  - tw1-f18-p7261911-l8998369-rare-food
  - tw1-f20-p1352227-l6796414-enough-stuff
  - tw1-f20-p3077578-l2076117-rare-food
  - tw1-f21-p0821921-l1613983-enough-stuff
  - tw1-f21-p1436429-l965389-rare-stuff
  - tw1-f22-p7178948-l9592695-enough-food
  - tw1-f22-p7335569-l8307118-enough-food
  - tw1-f23-p0393760-l7518485-rare-stuff
  - tw1-f23-p2923439-l1869992-enough-stuff
  - tw1-f23-p4360754-l8758310-enough-stuff
  - tw1-f23-p7820107-l5924599-enough-food
  - tw1-f23-p8546929-l2639251-enough-food
  - tw1-f25-p4392283-l5260705-enough-stuff
  - tw1-f30-p2567577-l5777774-rare-food
  - tw1-f30-p4661214-l8941680-enough-stuff
  - tw1-f31-p9269071-l7794658-rare-food
  - tw1-f33-p5062674-l1630729-rare-stuff
  - tw1-f33-p7974847-l8771751-enough-stuff
  - tw1-f33-p8775253-l2464133-rare-stuff
  - tw1-f36-p7630354-l4709827-enough-food
  - tw1-f37-p4122758-l924871-rare-stuff
  - tw1-f37-p5286766-l7431614-rare-stuff
  evidence:
    failed: 44
    successful: 16
    failed_episodes: 83
    successful_episodes: 45
    lift: 1.4637
- name: Remember Explored Rooms
  description: Do not explore a room you have already explored.
  provenance:
  - tw1-f00-p4054036-l2508812-enough-stuff
  - tw1-f00-p4625778-l6694329-enough-stuff
  - tw1-f00-p9059490-l6222157-enough-stuff
  - tw1-f01-p5914516-l8072556-rare-stuff
  - tw1-f02-p4820523-l9160246-enough-food
  - tw1-f02-p5836023-l6016102-enough-stuff
  - tw1-f03-p1110698-l1733497-enough-stuff
  - tw1-f03-p2302246-l1500239-enough-food
  - tw1-f05-p2389969-l685840-enough-food
  - tw1-f07-p0652838-l5545100-enough-food
  - tw1-f07-p0727829-l3986234-rare-food
  - tw1-f07-p6422145-l8467461-rare-food
  - tw1-f10-p0610946-l4722378-enough-stuff
  - tw1-f10-p5160047-l921453-rare-stuff
  - tw1-f12-p4255480-l8873078-enough-stuff
  - tw1-f15-p2234904-l9706100-enough-stuff
  - tw1-f15-p9315979-l2398223-enough-stuff
  - tw1-f16-p7741549-l1616940-rare-stuff
  - tw1-f16-p9342739-l2167767-enough-food
  - tw1-f17-p0154830-l2435563-rare-stuff
  - tw1-f17-p3956309-l8537161-rare-food
  - tw1-f18-p3172054-l9258249-rare-stuff
  - tw1-f18-p9430958-l8338990-enough-food
  - tw1-f23-p4360754-l8758310-enough-stuff
  - tw1-f23-p7820107-l5924599-enough-food
  - tw1-f23-p8546929-l2639251-enough-food
  - tw1-f26-p9432426-l7274445-rare-food
  - tw1-f27-p1989022-l7740497-enough-stuff
  - tw1-f30-p4661214-l8941680-enough-stuff
  - tw1-f30-p7225607-l8865334-enough-stuff
  - tw1-f36-p7630354-l4709827-enough-food
  evidence:
    failed: 31
    successful: 14
    failed_episodes: 83
    successful_episodes: 45
    lift: 1.1796
- name: Go Where the Work Is
  description: Do not walk into rooms you have fully seen when they hold nothing to fetch.
  provenance:
  - tw1-f07-p0652838-l5545100-enough-food
  - tw1-f08-p8675905-l912534-rare-stuff
  - tw1-f15-p9315979-l2398223-enough-stuff
  - tw1-f16-p7741549-l1616940-rare-stuff
  - tw1-f16-p9342739-l2167767-enough-food
  - tw1-f18-p9430958-l8338990-enough-food
  - tw1-f20-p1352227-l6796414-enough-stuff
  - tw1-f20-p3077578-l2076117-rare-food
  - tw1-f21-p1436429-l965389-rare-stuff
  - tw1-f23-p0393760-l7518485-rare-stuff
  - tw1-f23-p2923439-l1869992-enough-stuff
  - tw1-f30-p6980563-l1686832-enough-food
  - tw1-f36-p7630354-l4709827-enough-food
  evidence:
    failed: 13
    successful: 6
    failed_episodes: 83
    successful_episodes: 45
    lift: 1.1059
- name: Deliver Before Time Runs Out
  description: Head for the bed while there is still time to deliver.
  provenance:
  - tw1-f21-p1436429-l965389-rare-stuff
  evidence:
    failed: 1
    successful: 0
    failed_episodes: 83
    successful_episodes: 45
    lift: 1.1059
