@problemName BasicMotions
@timeStamps false
@missing false
@univariate false
@dimensions 2
@equalLength true
@seriesLength 4
@classLabel true Standing Running Walking Badminton
@data
0.079106,0.079106,-0.903497,1.116125:0.394032,0.394032,-3.66,0:Standing
-0.814523,-0.814523,2.5,12.75:1,-1,0.001,35.062:Running
