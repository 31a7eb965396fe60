@timeStamps true
@classLabel true a
@data
(0.5,1),(1.5,?),(4,3):(0.5,4),(1.5,5),(4,6):a
